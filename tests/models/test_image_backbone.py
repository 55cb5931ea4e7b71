"""Image side: ResNet-FPN shapes/gradients on the smoke profile, the official layer budget, the
patch pyramid."""

from __future__ import annotations

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.models.image_backbone import ImageBackbone, PatchFeaturePyramid, group_count


def test_group_count_follows_vision3d_rule():
    assert [group_count(c) for c in (128, 256, 512, 64, 24, 16, 8, 3)] == [
        16,
        32,
        32,
        8,
        2,
        2,
        1,
        1,
    ]


def test_smoke_shapes_and_every_parameter_gets_gradient():
    cfg = load_config("smoke")
    torch.manual_seed(0)
    net = ImageBackbone.from_config(cfg.model.image)
    h, w = cfg.data.image_size
    image = torch.randn(2, 1, h, w)
    coarse, fine = net(image)
    assert coarse.shape == (2, cfg.model.image.coarse_channels, h // 8, w // 8)
    assert fine.shape == (2, cfg.model.image.fine_channels, h, w)
    (coarse.square().mean() + fine.square().mean()).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_odd_sizes_work_and_samples_are_independent():
    torch.manual_seed(0)
    net = ImageBackbone(1, 8, 16, 4)
    a = torch.randn(1, 1, 37, 51)
    b = torch.randn(1, 1, 37, 51)
    coarse, fine = net(torch.cat([a, b]))
    assert coarse.shape == (2, 16, 5, 7) and fine.shape == (2, 4, 37, 51)
    torch.testing.assert_close(
        net(a)[1][0], fine[0], rtol=1e-5, atol=1e-5
    )  # GroupNorm: no batch coupling


def _conv(cin, cout, k):
    return cin * cout * k * k + cout


def _block(cin, cout, stride):  # conv1+GN, conv2+GN, optional shortcut conv+GN
    n = _conv(cin, cout, 3) + 2 * cout + _conv(cout, cout, 3) + 2 * cout
    return n + (_conv(cin, cout, 3) + 2 * cout if stride != 1 or cin != cout else 0)


def test_paper_width_has_the_official_layer_budget():
    b, c, f = 128, 512, 128
    expected = (
        _conv(1, b, 7)
        + 2 * b
        + 2 * _block(b, b, 1)
        + _block(b, 2 * b, 2)
        + _block(2 * b, 2 * b, 1)
        + _block(2 * b, 4 * b, 2)
        + _block(4 * b, 4 * b, 1)
        + _conv(4 * b, c, 1)
        + _conv(2 * b, c, 1)
        + _conv(c, c, 3)
        + 2 * c
        + _conv(c, 2 * b, 3)
        + _conv(b, 2 * b, 1)
        + _conv(2 * b, 2 * b, 3)
        + 4 * b
        + _conv(2 * b, b, 3)
        + _conv(b, b, 1)
        + _conv(b, b, 3)
        + 2 * b
        + _conv(b, b, 3)
        + _conv(b, f, 1)
    )
    net = ImageBackbone.from_config(load_config("paper").model.image)
    assert sum(p.numel() for p in net.parameters()) == expected


def test_patch_pyramid_halves_per_level_with_ceil():
    torch.manual_seed(0)
    pyr = PatchFeaturePyramid(16, 3)
    maps = pyr(torch.randn(1, 16, 24, 32, requires_grad=True))
    assert [tuple(m.shape[-2:]) for m in maps] == [(24, 32), (12, 16), (6, 8)]
    maps = PatchFeaturePyramid(16, 2)(torch.randn(1, 16, 3, 5))
    assert [tuple(m.shape[-2:]) for m in maps] == [(3, 5), (2, 3)]
    with pytest.raises(InputError, match="patch_scales"):
        PatchFeaturePyramid(16, 0)


def test_bad_input_shape_is_an_input_error():
    with pytest.raises(InputError, match="H, W >= 8"):
        ImageBackbone(1, 8, 16, 4)(torch.randn(1, 1, 4, 64))
