import numpy as np
import pytest
import torch
from torch.func import functional_call

from mincd_bench.errors import InputError
from mincd_bench.models.kpconv import KPConv, kernel_points


def _tiny(n=9, m=5, h=4, c_in=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    s_points = torch.rand(n, 3, generator=g, dtype=torch.float64) * 0.1
    q_points = s_points[:m] + 0.005 * torch.randn(m, 3, generator=g, dtype=torch.float64)
    s_feats = torch.randn(n, c_in, generator=g, dtype=torch.float64)
    idx = torch.randint(0, n, (m, h), generator=g)
    idx[0, -2:] = n  # padded entries
    idx[3, -1] = n
    return q_points, s_points, s_feats, idx


def _dense_reference(conv: KPConv, q, s, f, idx, normalization):
    """Loops over queries, neighbours and kernel points in float64."""
    kp = conv.kernel_points.double().numpy()
    w = conv.weights.detach().double().numpy()
    b = conv.bias.detach().double().numpy()
    q, s, f, idx = q.numpy(), s.numpy(), f.numpy(), idx.numpy()
    out = np.zeros((len(q), w.shape[2]))
    for m in range(len(q)):
        count = 0
        for h in range(idx.shape[1]):
            j = idx[m, h]
            if j == len(s):
                continue
            if (normalization == "positive" and f[j].sum() > 0) or normalization == "valid":
                count += 1
            for k in range(len(kp)):
                infl = max(0.0, 1.0 - np.linalg.norm(s[j] - q[m] - kp[k]) / conv.sigma)
                out[m] += infl * (f[j] @ w[k])
        out[m] = out[m] / max(count, 1) + b
    return out


@pytest.mark.parametrize("normalization", ["positive", "valid"])
def test_kpconv_matches_dense_reference(normalization):
    q, s, f, idx = _tiny()
    conv = KPConv(
        3, 4, 15, radius=0.0625, sigma=0.05, jitter_seed=3, normalization=normalization
    ).double()
    ours = conv(q, s, f, idx).detach().numpy()
    ref = _dense_reference(conv, q, s, f, idx, normalization)
    assert np.abs(ref).max() > 1e-3  # the neighbourhoods do reach the kernel points
    np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-12)


def test_kpconv_chunked_equals_unchunked():
    q, s, f, idx = _tiny(n=40, m=30, h=6)
    conv = KPConv(3, 5, 15, radius=0.0625, sigma=0.05).double()
    full = conv(q, s, f, idx)
    conv.chunk_rows = 7
    np.testing.assert_allclose(
        conv(q, s, f, idx).detach().numpy(), full.detach().numpy(), rtol=1e-12
    )


def test_kpconv_gradcheck_float64():
    q, s, f, idx = _tiny(n=8, m=5, h=4, c_in=2)
    conv = KPConv(2, 3, 15, radius=0.0625, sigma=0.05).double()
    w = conv.weights.detach().clone().requires_grad_(True)
    b = conv.bias.detach().clone().requires_grad_(True)
    f = f.clone().requires_grad_(True)

    def fn(feats, weights, bias):
        return functional_call(conv, {"weights": weights, "bias": bias}, (q, s, feats, idx))

    assert torch.autograd.gradcheck(fn, (f, w, b), eps=1e-6, atol=1e-6)


def test_kpconv_gradcheck_through_points():
    q, s, f, idx = _tiny(n=8, m=4, h=4, c_in=2, seed=1)
    conv = KPConv(2, 2, 15, radius=0.0625, sigma=0.05, normalization="valid").double()
    s = s.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda pts: conv(q, pts, f, idx), (s,), eps=1e-7, atol=1e-5)


def test_kernel_points_deterministic_and_shaped():
    a, b = kernel_points(15, 1.0), kernel_points(15, 1.0)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (15, 3)
    np.testing.assert_allclose(a[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a[1:], axis=1).mean(), 0.66, rtol=1e-9)
    pair = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(15)
    assert pair.min() > 0.3  # repelled: no two kernel points collapse
    j1, j2 = kernel_points(15, 2.0, jitter_seed=1), kernel_points(15, 2.0, jitter_seed=1)
    np.testing.assert_array_equal(j1, j2)
    assert not np.allclose(j1, kernel_points(15, 2.0, jitter_seed=2))
    # the jitter is a turn about z plus small noise: radii are kept up to the noise
    np.testing.assert_allclose(np.linalg.norm(j1, axis=1), 2 * np.linalg.norm(a, axis=1), atol=0.1)


def test_kpconv_bad_input():
    q, s, f, idx = _tiny()
    conv = KPConv(3, 4, 15, radius=0.0625, sigma=0.05).double()
    with pytest.raises(InputError, match="s_feats"):
        conv(q, s, f[:, :2], idx)
    with pytest.raises(InputError, match="normalization"):
        KPConv(3, 4, 15, 0.0625, 0.05, normalization="mean")
