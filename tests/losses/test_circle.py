"""Circle losses: a hand-computed value, the coarse negative-mask switch, the fine masks, edge
cases."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from mincd_bench.config import load_config
from mincd_bench.geometry.camera import (
    apply_transform,
    backproject,
    inverse_transform,
    make_transform,
)
from mincd_bench.losses import CoarseCircleLoss, FineCircleLoss, circle_loss
from mincd_bench.models.image_patches import PatchOverlaps

KW = dict(pos_margin=0.1, neg_margin=1.4, pos_optimal=0.1, neg_optimal=1.4)


def _lse(values):
    return math.log(sum(math.exp(v) for v in values))


def _softplus(x):
    return math.log1p(math.exp(x))


def test_circle_loss_hand_computed():
    g = 10.0
    d = torch.tensor([[0.2, 1.0], [1.2, 0.3]], dtype=torch.float64, requires_grad=True)
    pos = torch.eye(2, dtype=torch.bool)
    neg = ~pos
    scales = torch.tensor([[0.5, 0.0], [0.0, 1.0]], dtype=torch.float64)
    # positives: weight max(0, d - 0.1) * scale, logit g (d - 0.1) w; non-positives contribute logit
    # 0
    lp = {(0, 0): g * 0.1 * (0.1 * 0.5), (1, 1): g * 0.2 * (0.2 * 1.0)}
    # negatives: weight max(0, 1.4 - d), logit g (1.4 - d) w
    ln = {(0, 1): g * 0.4 * 0.4, (1, 0): g * 0.2 * 0.2}

    def term(cells):
        return (
            _softplus(_lse([lp.get(c, 0.0) for c in cells]) + _lse([ln.get(c, 0.0) for c in cells]))
            / g
        )

    rows = [term([(0, 0), (0, 1)]), term([(1, 0), (1, 1)])]
    cols = [term([(0, 0), (1, 0)]), term([(0, 1), (1, 1)])]
    want = (sum(rows) / 2 + sum(cols) / 2) / 2
    got = circle_loss(d, pos, neg, log_scale=g, pos_scales=scales, **KW)
    assert abs(got.item() - want) < 1e-12
    got.backward()
    assert d.grad[0, 0] > 0 and d.grad[0, 1] < 0  # pull positives together, push negatives apart


def test_rows_without_both_kinds_are_ignored_and_empty_is_zero():
    d = torch.tensor([[0.5, 0.9, 0.4], [0.7, 0.8, 0.2]], requires_grad=True)
    pos = torch.tensor([[True, False, False], [False, False, False]])
    neg = torch.tensor([[False, True, True], [True, True, False]])
    full = circle_loss(d, pos, neg, log_scale=24, **KW)
    # row 1 has no positive, columns 1 and 2 no positive: only row 0 and column 0 count
    assert torch.isfinite(full) and full > 0
    lse = lambda x: torch.logsumexp(x, 0)  # noqa: E731
    wp = (d - 0.1).clamp(min=0).detach()
    wn = (1.4 - d).clamp(min=0).detach()
    lp = torch.where(pos, 24 * (d - 0.1) * wp, torch.zeros_like(d))
    ln = torch.where(neg, 24 * (1.4 - d) * wn, torch.zeros_like(d))
    r0 = F.softplus(lse(lp[0]) + lse(ln[0])) / 24
    c0 = F.softplus(lse(lp[:, 0]) + lse(ln[:, 0])) / 24
    torch.testing.assert_close(full, (r0 + c0) / 2)
    zero = circle_loss(d, torch.zeros_like(pos), neg, log_scale=24, **KW)
    assert zero.item() == 0.0
    zero.backward()
    assert d.grad is not None and (d.grad == 0).all()


def test_coarse_negative_mask_switch():
    cfg = load_config("smoke")
    torch.manual_seed(0)
    img = F.normalize(torch.randn(3, 8), dim=1)
    pcd = F.normalize(torch.randn(2, 8), dim=1)
    # pair (0,0) positive; pair (0,1), in the same row: img side 0.1, pcd side 0.9 (min 0.1, max
    # 0.9)
    ov = PatchOverlaps(
        torch.tensor([0, 0]),
        torch.tensor([0, 1]),
        torch.tensor([0.8, 0.1]),
        torch.tensor([0.6, 0.9]),
    )
    dists = torch.sqrt((2 - 2 * img @ pcd.t()).clamp(min=0) + 1e-8)
    pos = torch.zeros(3, 2, dtype=torch.bool)
    pos[0, 0] = True
    scales = torch.zeros(3, 2)
    scales[0, 0] = math.sqrt(0.6)
    neg_paper = ~pos
    neg_paper[0, 1] = False  # max overlap 0.9: not a negative
    neg_official = ~pos  # min overlap 0.1 < 0.2: a negative
    kw = dict(log_scale=40, pos_scales=scales, **KW)
    paper = CoarseCircleLoss(cfg)(img, pcd, ov)
    torch.testing.assert_close(paper, circle_loss(dists, pos, neg_paper, **kw))
    cfg.loss.official_negative_mask = True
    official = CoarseCircleLoss(cfg)(img, pcd, ov)
    torch.testing.assert_close(official, circle_loss(dists, pos, neg_official, **kw))
    assert not torch.isclose(paper, official)


def _fine_scene():
    """Pixels on a 1 m plane; the cloud = their back-projections moved into a cloud frame."""
    k = torch.tensor([[50.0, 0, 16], [0, 50.0, 12], [0, 0, 1]])
    depth = torch.ones(24, 32)
    uv = torch.tensor([[4, 4], [5, 4], [20, 10], [28, 20]])
    cam = backproject(uv.float(), depth[uv[:, 1], uv[:, 0]], k)
    cloud_to_camera = make_transform(torch.eye(3), torch.tensor([0.1, 0.0, 0.2]))
    points = apply_transform(cam, inverse_transform(cloud_to_camera))
    return k, depth, uv, points, cloud_to_camera


def test_fine_loss_masks_from_3d_and_2d_radii():
    cfg = load_config(
        "smoke", ["loss.fine.positive_radius_2d=2.0", "loss.fine.negative_radius_2d=3.0"]
    )
    k, depth, uv, points, c2c = _fine_scene()
    torch.manual_seed(0)
    feats_img = F.normalize(torch.randn(8, 24, 32), dim=0)
    feats_pcd = F.normalize(torch.randn(4, 8), dim=1)
    loss = FineCircleLoss(cfg)(feats_img, feats_pcd, uv, torch.arange(4), depth, k, points, c2c)
    # GT pair i<->i: 0 m / 0 px (positive). Pixels (4,4),(5,4): 1 px = 2 cm apart -> also positive
    # across (3D 0.02 < 0.0375, 2D 1 < 2); all other pairs are >= 15 px apart -> negative.
    pos = torch.eye(4, dtype=torch.bool)
    pos[0, 1] = pos[1, 0] = True
    neg = ~pos
    fi = feats_img[:, uv[:, 1], uv[:, 0]].t()
    sq = (2 - 2 * fi @ feats_pcd.t()).clamp(min=0)
    torch.testing.assert_close(loss, circle_loss(sq, pos, neg, log_scale=24, **KW))
    cfg.loss.fine.squared_distance = False
    l2 = FineCircleLoss(cfg)(feats_img, feats_pcd, uv, torch.arange(4), depth, k, points, c2c)
    torch.testing.assert_close(l2, circle_loss(torch.sqrt(sq + 1e-8), pos, neg, log_scale=24, **KW))
    # smoke's own radii (the paper's 8 / 12 px at 64 wide: 0.8 / 1.2 px): the pair 1 px apart is
    # neither
    smoke = load_config("smoke")
    assert (smoke.loss.fine.positive_radius_2d, smoke.loss.fine.negative_radius_2d) == (0.8, 1.2)
    band = FineCircleLoss(smoke)(feats_img, feats_pcd, uv, torch.arange(4), depth, k, points, c2c)
    neg[0, 1] = neg[1, 0] = False
    torch.testing.assert_close(
        band, circle_loss(sq, torch.eye(4, dtype=torch.bool), neg, log_scale=24, **KW)
    )


def test_fine_loss_samples_at_most_max_correspondences():
    cfg = load_config("smoke")
    cfg.loss.fine.max_correspondences = 3
    k, depth, uv, points, c2c = _fine_scene()
    feats_img = F.normalize(torch.randn(8, 24, 32), dim=0).requires_grad_()
    feats_pcd = F.normalize(torch.randn(4, 8), dim=1).requires_grad_()
    seen = set()
    for seed in range(6):
        torch.manual_seed(seed)
        loss = FineCircleLoss(cfg)(feats_img, feats_pcd, uv, torch.arange(4), depth, k, points, c2c)
        loss.backward()
        used = int((feats_pcd.grad.abs().sum(1) > 0).sum())
        assert used <= 3
        seen.add(round(loss.item(), 6))
        feats_pcd.grad = None
    assert len(seen) > 1  # different subsets
    empty = FineCircleLoss(cfg)(
        feats_img, feats_pcd, uv[:0], torch.arange(0), depth, k, points, c2c
    )
    assert empty.item() == 0.0
