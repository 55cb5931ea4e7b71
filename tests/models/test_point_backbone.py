import numpy as np
import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.models.kpconv import KPConv
from mincd_bench.models.point_backbone import PointBackbone, group_count, upsample
from mincd_bench.models.pyramid import build_pyramid, calibrate_neighbor_limits, pyramid_params


def _cloud(n, seed=0):
    """A floor and two walls of a 1.2 m corner, sampled uniformly."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 1.2, (n, 2))
    side = rng.integers(0, 3, n)
    pts = np.zeros((n, 3))
    pts[side == 0] = np.c_[a[side == 0], np.zeros((side == 0).sum())]
    pts[side == 1] = np.c_[a[side == 1, 0], np.zeros((side == 1).sum()), a[side == 1, 1]]
    pts[side == 2] = np.c_[np.zeros((side == 2).sum()), a[side == 2]]
    return pts.astype(np.float32)


def _smoke_pyramid(cfg, n=512, seed=0):
    pts = _cloud(n, seed)
    stages, voxel, radius = pyramid_params(cfg)
    limits = calibrate_neighbor_limits([pts], stages, voxel, radius, sample_threshold=None)
    return build_pyramid(pts, stages, voxel, radius, limits)


def test_smoke_backbone_shapes_and_gradients():
    torch.manual_seed(0)
    cfg = load_config("smoke").model.point
    pyr = _smoke_pyramid(cfg)
    model = PointBackbone(cfg)
    coarse, fine = model(torch.ones(len(pyr.points[0]), cfg.in_channels), pyr)
    assert coarse.shape == (len(pyr.points[-1]), cfg.coarse_channels)
    assert fine.shape == (len(pyr.points[0]), cfg.fine_channels)
    assert torch.isfinite(coarse).all() and torch.isfinite(fine).all()
    (coarse.square().mean() + fine.square().mean()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_backbone_is_deterministic_and_switches_run():
    cfg = load_config("smoke").model.point
    pyr = _smoke_pyramid(cfg, n=300, seed=1)
    feats = torch.ones(len(pyr.points[0]), 1)
    torch.manual_seed(0)
    a = PointBackbone(cfg)(feats, pyr)[1]
    torch.manual_seed(0)
    b = PointBackbone(cfg)(feats, pyr)[1]
    assert torch.equal(a, b)
    cfg2 = load_config(
        "smoke", ["model.point.init_channels=4", "model.point.coarse_channels=64"]
    ).model.point
    cfg2.update(upsampling="nearest", kernel_jitter=False, kpconv_normalization="valid")
    model = PointBackbone(cfg2)
    coarse, fine = model(feats, pyr)
    assert coarse.shape[1] == 64 and fine.shape[0] == len(feats)
    assert all(
        m.kernel_points.equal(model.stem.conv.kernel_points)
        for m in model.modules()
        if isinstance(m, KPConv) and m.radius == model.stem.conv.radius
    )


def test_decoder_equals_unary_on_concatenation():
    """The decoder's linear-before-upsampling equals the official Unary(cat[upsample(x), skip])."""
    torch.manual_seed(0)
    cfg = load_config("smoke").model.point
    pyr = _smoke_pyramid(cfg, n=400)
    model = PointBackbone(cfg).double()
    dec = model.decoders[0]
    x = torch.randn(len(pyr.points[1]), dec.up_channels, dtype=torch.float64)
    skip = torch.randn(
        len(pyr.points[0]), dec.mlp.in_features - dec.up_channels, dtype=torch.float64
    )
    p0, p1 = pyr.points[0].double(), pyr.points[1].double()
    ours = dec(p0, p1, x, skip, pyr.upsampling[0], "interpolate")
    ref = dec.act(
        dec.norm(
            dec.mlp(torch.cat([upsample(p0, p1, x, pyr.upsampling[0], "interpolate"), skip], 1))
        )
    )
    torch.testing.assert_close(ours, ref, rtol=1e-10, atol=1e-10)


def test_upsample_against_dense_formula():
    pyr = _smoke_pyramid(load_config("smoke").model.point, n=300)
    q, s, up = pyr.points[0].double(), pyr.points[1].double(), pyr.upsampling[0]
    x = torch.randn(len(s), 5, dtype=torch.float64)
    ref = torch.zeros(len(q), 5, dtype=torch.float64)
    for i in range(len(q)):
        js = [j for j in up[i].tolist() if j < len(s)]
        w = torch.stack([1.0 / ((q[i] - s[j]).pow(2).sum() + 1e-8) for j in js])
        w = w / (w.sum() + 1e-8)
        ref[i] = (w[:, None] * x[js]).sum(0)
    torch.testing.assert_close(upsample(q, s, x, up, "interpolate"), ref, rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(upsample(q, s, x, up, "nearest"), x[up[:, 0]])
    x2 = torch.randn(len(s), 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f: upsample(q, s, f, up, "interpolate"), (x2,))


def _official_param_count(in_ch: int, init: int, fine: int, k: int = 15, stages: int = 4) -> int:
    """2D3D-MATR's PointBackbone counted layer by layer (KPConv with bias, Linear with bias,
    GroupNorm affine), independently of the module code."""
    lin = lambda a, b: a * b + b  # noqa: E731
    gn = lambda c: 2 * c  # noqa: E731
    conv = lambda a, b: k * a * b + b + gn(b)  # noqa: E731
    unary = lambda a, b: lin(a, b) + gn(b)  # noqa: E731

    def res(a, b):
        mid = b // 4
        return unary(a, mid) + conv(mid, mid) + unary(mid, b) + (unary(a, b) if a != b else 0)

    w = [2**s * init for s in range(1, stages + 1)]
    total = conv(in_ch, init) + res(init, w[0])
    for s in range(1, stages):
        total += res(w[s - 1], w[s - 1]) + res(w[s - 1], w[s]) + res(w[s], w[s])
    total += sum(unary(w[i + 1] + w[i], w[i]) for i in range(stages - 1))
    return total + lin(w[0], fine)


@pytest.mark.parametrize("profile", ["smoke", "cpu", "paper"])
def test_parameter_count_matches_official_layout(profile):
    cfg = load_config(profile).model.point
    model = PointBackbone(cfg)
    ours = sum(p.numel() for p in model.parameters())
    assert ours == _official_param_count(
        cfg.in_channels, cfg.init_channels, cfg.fine_channels, cfg.kernel_size, cfg.num_stages
    )


def test_group_count_like_vision3d():
    assert [group_count(c) for c in (16, 32, 64, 128, 256, 512, 1024, 48)] == [
        2,
        4,
        8,
        16,
        32,
        32,
        32,
        4,
    ]
    assert group_count(8) == 1 and group_count(4) == 1


def test_backbone_bad_input():
    cfg = load_config("smoke").model.point
    with pytest.raises(InputError, match="coarse_channels"):
        PointBackbone({**cfg, "coarse_channels": 7})
    with pytest.raises(InputError, match="upsampling"):
        PointBackbone({**cfg, "upsampling": "cubic"})
    with pytest.raises(InputError, match="init_channels"):
        PointBackbone({k: v for k, v in cfg.items() if k != "init_channels"})
    model = PointBackbone(cfg)
    pyr = _smoke_pyramid(cfg, n=200)
    with pytest.raises(InputError, match="feats"):
        model(torch.ones(5, 1), pyr)


@pytest.mark.slow
def test_paper_profile_runs_30000_points_on_cpu():
    cfg = load_config("paper").model.point
    pts = _cloud(30000, seed=2)
    stages, voxel, radius = pyramid_params(cfg)
    limits = calibrate_neighbor_limits([pts], stages, voxel, radius)
    pyr = build_pyramid(pts, stages, voxel, radius, limits)
    model = PointBackbone(cfg)
    coarse, fine = model(torch.ones(30000, 1), pyr)
    assert coarse.shape == (len(pyr.points[-1]), 1024) and fine.shape == (30000, 128)
    (coarse.square().mean() + fine.square().mean()).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters())
