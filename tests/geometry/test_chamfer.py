"""Chamfer distance: brute-force reference, options, masks, chunked memory-bounded gradients."""

import pytest
import torch
from torch.autograd import gradcheck

from mincd_bench.errors import InputError
from mincd_bench.geometry.chamfer import chamfer_distance, nearest_neighbours


def _sets(b, m, n, d, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, m, d, generator=g), torch.randn(b, n, d, generator=g)


def _reference(x, y, squared, reduction, truncation=None):
    dist = ((x[:, :, None] - y[:, None]) ** 2).sum(-1).sqrt()
    out = 0
    for d in (dist.min(2).values, dist.min(1).values):
        if truncation is not None:
            d = d.clamp_max(truncation)
        d = d**2 if squared else d
        out = out + (d.mean(1) if reduction == "mean" else d.sum(1))
    return out


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("squared", [True, False])
@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_matches_brute_force(dim, squared, reduction):
    x, y = _sets(3, 37, 53, dim)
    got = chamfer_distance(x, y, squared=squared, reduction=reduction, chunk_size=8)
    assert torch.allclose(got, _reference(x, y, squared, reduction), atol=1e-12)


def test_truncation_directions_unbatched_and_masks():
    x, y = _sets(2, 20, 30, 3, seed=1)
    assert torch.allclose(
        chamfer_distance(x, y, truncation=0.3), _reference(x, y, True, "mean", 0.3)
    )
    both = chamfer_distance(x, y, reduction="sum")
    assert torch.allclose(
        both,
        chamfer_distance(x, y, direction="x_to_y", reduction="sum")
        + chamfer_distance(x, y, direction="y_to_x", reduction="sum"),
    )
    assert torch.allclose(chamfer_distance(x[0], y[0]), _reference(x[:1], y[:1], True, "mean")[0])
    # masked (padded) points behave as if absent
    xm = torch.cat([x, torch.full((2, 5, 3), 100.0)], 1)
    mask = torch.cat([torch.ones(2, 20, dtype=torch.bool), torch.zeros(2, 5, dtype=torch.bool)], 1)
    assert torch.allclose(chamfer_distance(xm, y, x_mask=mask), chamfer_distance(x, y))
    assert torch.allclose(
        chamfer_distance(y, xm, y_mask=mask, reduction="sum"),
        chamfer_distance(y, x, reduction="sum"),
    )
    # identical sets: zero, with a finite (zero) gradient even for unsquared distances
    z = x.clone().requires_grad_()
    out = chamfer_distance(z, x, squared=False).sum()
    out.backward()
    assert out.item() == 0 and torch.equal(z.grad, torch.zeros_like(z))


def test_no_valid_target():
    x, y = _sets(1, 4, 5, 2)
    none = torch.zeros(1, 5, dtype=torch.bool)
    with pytest.raises(InputError, match="no valid target"):
        chamfer_distance(x, y, y_mask=none)
    out = chamfer_distance(x, y, y_mask=none, truncation=0.5, reduction="sum")
    assert torch.allclose(
        out, torch.tensor([4 * 0.25])
    )  # x->y: each point truncated; y->x: no source


def test_gradcheck_both_inputs():
    x, y = _sets(2, 6, 7, 3, seed=2)
    x.requires_grad_()
    y.requires_grad_()
    assert gradcheck(lambda a, b: chamfer_distance(a, b, chunk_size=2), (x, y))
    d = chamfer_distance(x, y, squared=False, reduction="sum", direction="x_to_y")
    assert (
        0 < (((x[:, :, None] - y[:, None]) ** 2).sum(-1).sqrt().amin(-1) > 1.2).sum() < 12
    )  # truncation is active for some points only
    assert (d > 0).all()
    assert gradcheck(
        lambda a, b: chamfer_distance(
            a, b, squared=False, reduction="sum", truncation=1.2, chunk_size=3
        ),
        (x, y),
    )


def test_chunking_does_not_change_values_or_gradients():
    x, y = _sets(1, 300, 200, 3, seed=3)
    grads = []
    for chunk in (7, 64, 100000):
        a, b = x.clone().requires_grad_(), y.clone().requires_grad_()
        chamfer_distance(a, b, squared=False, chunk_size=chunk).sum().backward()
        grads.append((a.grad, b.grad))
    for ga, gb in grads[1:]:
        assert torch.allclose(ga, grads[0][0]) and torch.allclose(gb, grads[0][1])
    idx = nearest_neighbours(x, y, chunk_size=13)
    assert torch.equal(idx, ((x[:, :, None] - y[:, None]) ** 2).sum(-1).argmin(-1))


def test_graph_holds_no_pairwise_matrix():
    """Every tensor saved for backward is O(M + N), never M x N."""
    x, y = _sets(1, 500, 400, 3, seed=4)
    x.requires_grad_()
    saved = []

    def pack(t):
        saved.append(t.numel())
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        chamfer_distance(x, y, chunk_size=50)
    assert saved and max(saved) <= 3 * 500


@pytest.mark.parametrize(
    "args, kwargs, message",
    [
        ((torch.zeros(1, 3, 3), torch.zeros(1, 3, 2)), {}, "same B and D"),
        ((torch.zeros(1, 3, 4), torch.zeros(1, 3, 4)), {}, "2D or 3D"),
        ((torch.zeros(1, 3, 3), torch.zeros(1, 3, 3)), {"reduction": "max"}, "reduction"),
        ((torch.zeros(1, 3, 3), torch.zeros(1, 3, 3)), {"direction": "up"}, "direction"),
        ((torch.zeros(1, 3, 3), torch.zeros(1, 3, 3)), {"truncation": -1.0}, "truncation"),
        ((torch.full((1, 3, 3), float("inf")), torch.zeros(1, 3, 3)), {}, "NaN or inf"),
        (
            (torch.zeros(1, 3, 3), torch.zeros(1, 3, 3)),
            {"x_mask": torch.ones(1, 4, dtype=torch.bool)},
            "x_mask",
        ),
    ],
)
def test_bad_input(args, kwargs, message):
    with pytest.raises(InputError, match="chamfer.*" + message):
        chamfer_distance(*args, **kwargs)
