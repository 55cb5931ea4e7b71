"""Coarse transformer: Fourier embedding values, shapes/gradients (smoke), float64 gradcheck, masks,
blocks."""

from __future__ import annotations

import math

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.models.transformer import CoarseTransformer, FourierEmbedding, token_pixels


def test_fourier_embedding_values():
    emb = FourierEmbedding(2)
    x = torch.tensor([[0.5, -1.0]], dtype=torch.float64)
    out = emb(x)
    assert out.shape == (1, emb.out_dim(2)) == (1, 10)
    # [x, sin(2^k x_d) for k, d (k major), cos(...)]
    thetas = [0.5, -1.0, 1.0, -2.0]
    want = [0.5, -1.0] + [math.sin(t) for t in thetas] + [math.cos(t) for t in thetas]
    torch.testing.assert_close(out[0], torch.tensor(want, dtype=torch.float64))


def test_token_pixels_row_major_normalised_uv():
    px = token_pixels(3, 4)
    assert px.shape == (12, 2)
    torch.testing.assert_close(px[0], torch.tensor([0.0, 0.0]))
    torch.testing.assert_close(px[3], torch.tensor([1.0, 0.0]))  # end of the first row: u = 1
    torch.testing.assert_close(px[8], torch.tensor([0.0, 1.0]))  # start of the last row: v = 1
    torch.testing.assert_close(px[5], torch.tensor([1 / 3, 0.5]))


def test_smoke_shapes_and_gradients():
    cfg = load_config("smoke")
    torch.manual_seed(0)
    net = CoarseTransformer.from_config(cfg)
    h, w = cfg.model.transformer.image_tokens
    img = torch.randn(1, h * w, cfg.model.image.coarse_channels)
    pcd = torch.randn(1, 7, cfg.model.point.coarse_channels)
    out_i, out_p = net(img, token_pixels(h, w)[None], pcd, torch.randn(1, 7, 3))
    d = cfg.model.transformer.output_dim
    assert out_i.shape == (1, h * w, d) and out_p.shape == (1, 7, d)
    (out_i.square().mean() + out_p.square().mean()).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_gradcheck_float64():
    torch.manual_seed(0)
    net = CoarseTransformer(3, 2, 4, 3, 2, ["self", "cross"], fourier_length=2).double()
    args = (
        torch.randn(1, 3, 3, dtype=torch.float64, requires_grad=True),
        torch.rand(1, 3, 2, dtype=torch.float64, requires_grad=True),
        torch.randn(1, 2, 2, dtype=torch.float64, requires_grad=True),
        torch.randn(1, 2, 3, dtype=torch.float64, requires_grad=True),
    )
    assert torch.autograd.gradcheck(
        lambda *a: torch.cat([o.flatten() for o in net(*a)]), args, eps=1e-6, atol=1e-5
    )


def test_masked_point_token_does_not_reach_image_tokens():
    torch.manual_seed(0)
    net = CoarseTransformer(3, 4, 8, 8, 2, ["self", "cross", "self", "cross"]).eval()
    img, px = torch.randn(1, 5, 3), torch.rand(1, 5, 2)
    pcd, pts = torch.randn(1, 4, 4), torch.randn(1, 4, 3)
    mask = torch.tensor([[True, True, True, False]])
    a, _ = net(img, px, pcd, pts, pcd_mask=mask)
    pcd2 = pcd.clone()
    pcd2[0, 3] += 5.0
    b, _ = net(img, px, pcd2, pts, pcd_mask=mask)
    torch.testing.assert_close(a, b)
    c, _ = net(img, px, pcd2, pts)  # unmasked: it does
    assert not torch.allclose(a, c)


def test_cross_block_order_and_shared_layer():
    """A cross block updates the image first, then points attend to the UPDATED image tokens."""
    torch.manual_seed(0)
    net = CoarseTransformer(3, 4, 8, 8, 2, ["cross"], fourier_length=None).eval()
    img, px, pcd, pts = (
        torch.randn(1, 5, 3),
        torch.rand(1, 5, 2),
        torch.randn(1, 4, 4),
        torch.randn(1, 4, 3),
    )
    out_i, out_p = net(img, px, pcd, pts)
    layer = net.layers[0]
    ti, tp = net.img_in(img), net.pcd_in(pcd)
    ti2 = layer(ti, tp)
    torch.testing.assert_close(out_i, net.out(ti2))
    torch.testing.assert_close(out_p, net.out(layer(tp, ti2)))
    assert len(net.layers) == 1  # one layer per block, shared by both modalities


def test_bad_blocks_and_heads():
    with pytest.raises(InputError, match="blocks"):
        CoarseTransformer(3, 4, 8, 8, 2, ["self", "mix"])
    with pytest.raises(InputError, match="divisible"):
        CoarseTransformer(3, 4, 10, 8, 4, ["self"])
