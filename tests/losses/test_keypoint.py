"""L_key (Eq. 14) pieces: per-point scores (Eq. 15), the keypoint distances of the overlap mask in
P, the soft IoU, the official MSE."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from mincd_bench.geometry.camera import (
    apply_transform,
    backproject,
    inverse_transform,
    make_transform,
)
from mincd_bench.losses.keypoint import (
    keypoint_iou_loss,
    keypoint_mse_loss,
    keypoint_pixel_distances,
    keypoint_scores,
    mask_share,
    select_keypoints,
)
from mincd_bench.metrics.keypoints import keypoint_quality

K = torch.tensor([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]], dtype=torch.float64)


def _pose():
    a = 0.2
    r = torch.tensor(
        [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]],
        dtype=torch.float64,
    )
    return make_transform(r, torch.tensor([0.05, -0.02, 0.1], dtype=torch.float64))


def test_scores_match_brute_force_and_have_gradients():
    g = torch.Generator().manual_seed(0)
    fq = F.normalize(torch.randn(7, 16, generator=g, dtype=torch.float64), dim=1).requires_grad_()
    fp = F.normalize(torch.randn(30, 16, generator=g, dtype=torch.float64), dim=1).requires_grad_()
    s, nearest = keypoint_scores(fq, fp, chunk_size=4)
    d = torch.cdist(fp, fq)
    torch.testing.assert_close(s, torch.exp(-d.min(1).values))
    assert torch.equal(nearest, d.argmin(1))
    assert ((s > 0) & (s <= 1)).all()
    # the gradient of the selected distance (nearest fixed): gradcheck in float64
    assert torch.autograd.gradcheck(lambda a, b: keypoint_scores(a, b)[0], (fq, fp))
    s0, _ = keypoint_scores(fq[:0], fp)
    assert (s0 == 0).all() and s0.requires_grad


def test_identical_features_score_one_without_nan_gradient():
    f = F.normalize(torch.randn(5, 8), dim=1).requires_grad_()
    s, _ = keypoint_scores(f, f.detach().clone())
    torch.testing.assert_close(s, torch.ones(5))
    s.sum().backward()
    assert torch.isfinite(f.grad).all()


def test_keypoint_pixel_distances_against_known_projections():
    t = _pose()
    kp = torch.tensor([[10.0, 10.0], [40.0, 30.0]], dtype=torch.float64)
    depth = torch.full((48, 64), 2.0, dtype=torch.float64)  # a wall at 2 m
    # pixels at known offsets from the keypoints, back-projected at 2 m and moved to the cloud frame
    pix = torch.tensor(
        [[10.0, 10.0], [11.0, 11.0], [12.0, 10.0], [40.0, 32.5], [25.0, 20.0]], dtype=torch.float64
    )
    cam = backproject(pix, torch.full((5,), 2.0, dtype=torch.float64), K)
    behind = torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64)  # z < 0: never in the mask
    points = apply_transform(torch.cat([cam, behind]), inverse_transform(t))
    d2 = keypoint_pixel_distances(kp, points, t, K, depth, 0.05)
    torch.testing.assert_close(
        d2[:5], torch.tensor([0.0, 2.0, 4.0, 6.25, 325.0], dtype=torch.float64)
    )
    assert math.isinf(d2[5])
    assert torch.isinf(
        keypoint_pixel_distances(kp[:0], points, t, K, depth, 0.05)
    ).all()  # no keypoint


def test_occluded_and_depth_hole_points_are_not_in_the_overlap_nor_in_table5_gt():
    """Issue 12 item 4: a point 1 m behind the wall at a keypoint's pixel projects onto it (0 px)
    but is occluded; a point on a depth hole is not seen either. Neither is a positive of L_key, nor
    in Table 5's GT set (the recall denominator)."""
    t = _pose()
    kp = torch.tensor([[10.0, 10.0], [40.0, 30.0]], dtype=torch.float64)
    depth = torch.full((48, 64), 2.0, dtype=torch.float64)
    depth[30, 40] = 0.0  # no depth at the second keypoint
    pix = torch.tensor(
        [[10.0, 10.0], [10.0, 10.0], [40.0, 30.0], [11.0, 10.0]], dtype=torch.float64
    )
    z = torch.tensor(
        [2.0, 3.0, 2.0, 2.04], dtype=torch.float64
    )  # visible, occluded, on the hole, within 5 cm
    points = apply_transform(backproject(pix, z, K), inverse_transform(t))
    d2 = keypoint_pixel_distances(kp, points, t, K, depth, 0.05)
    inf = math.inf
    torch.testing.assert_close(
        d2, torch.tensor([0.0, inf, inf, 1.0], dtype=torch.float64), rtol=0, atol=1e-12
    )
    # every point scores as learned: precision 2/4, recall 2/2 (the occluded and hole points are not
    # GT)
    q = keypoint_quality(torch.ones(4, dtype=torch.float64), d2, score_threshold=0.5, radius_px=3.0)
    assert q == {"key_precision": 0.5, "key_recall": 1.0, "key_count": 4.0}


def test_iou_loss_by_hand():
    scores = torch.tensor([0.9, 0.8, 0.5, 0.7], requires_grad=True)
    mask = torch.tensor([True, False, True, True])
    loss = keypoint_iou_loss(scores, mask, learned=0.67)
    # a = [0.9, 0.8, 0, 0.7]; intersection 0.9 + 0.7 = 1.6; union 1 + 0.8 + 1 + 1 = 3.8
    assert float(loss.detach()) == pytest.approx(-1.6 / 3.8)
    loss.backward()
    expected = [
        -1 / 3.8,
        1.6 / 3.8**2,
        0.0,
        -1 / 3.8,
    ]  # up inside the mask, down outside, none below s_th
    torch.testing.assert_close(scores.grad, torch.tensor(expected))


def test_iou_loss_is_zero_with_graph_when_nothing_passes():
    scores = torch.tensor([0.3, 0.2], requires_grad=True)
    for mask in (torch.tensor([False, False]), torch.tensor([True, False])):
        loss = keypoint_iou_loss(scores, mask, learned=0.67)
        assert float(loss.detach()) == 0.0 and loss.requires_grad
        loss.backward()
        assert torch.isfinite(scores.grad).all()
    assert (
        float(keypoint_iou_loss(torch.ones(3), torch.ones(3, dtype=torch.bool), 0.5)) == -1.0
    )  # perfect


# a fixed score vector (the cpu profile's scale: 0.33-0.48) with ties at 0.45 and 0.42
SCORES = torch.tensor([0.42, 0.45, 0.33, 0.45, 0.40, 0.48, 0.42, 0.36, 0.45, 0.39])


def _indices(mask):
    return torch.nonzero(mask).flatten().tolist()


@pytest.mark.parametrize(
    "share, expected",
    [
        (0.28, [1, 3, 5]),  # round(2.8) = 3: 0.48, then the two lowest indices of the 0.45 tie
        (0.25, [1, 3, 5]),  # 2.5 rounds half up to 3
        (0.5, [0, 1, 3, 5, 8]),  # 5: every 0.45, then the lower index of the 0.42 tie
        (0.6, [0, 1, 3, 5, 6, 8]),  # 6: the whole 0.42 tie
        (0.01, [5]),  # round(0.1) = 0 -> at least one point
        (1.0, list(range(10))),
    ],
)
def test_select_keypoints_by_share_keeps_the_best_scores_ties_to_the_lower_index(share, expected):
    mask = select_keypoints(SCORES, share=share)
    assert mask.dtype == torch.bool and _indices(mask) == expected
    assert mask_share(mask) == len(expected) / 10


def test_select_keypoints_by_threshold_and_bad_calls():
    assert _indices(select_keypoints(SCORES, threshold=0.42)) == [0, 1, 3, 5, 6, 8]
    assert (
        _indices(select_keypoints(SCORES, threshold=math.exp(-0.4))) == []
    )  # the paper's s_th: none at this scale
    assert _indices(select_keypoints(SCORES.flip(0), share=0.28)) == [
        1,
        4,
        6,
    ]  # flipped: 0.48 at 4, 0.45 at 1, 6, 8
    assert select_keypoints(SCORES[:0], share=0.28).shape == (0,)
    assert math.isnan(mask_share(torch.zeros(0, dtype=torch.bool)))
    for kwargs in ({}, {"threshold": 0.4, "share": 0.28}):
        with pytest.raises(ValueError, match="exactly one"):
            select_keypoints(SCORES, **kwargs)


def test_iou_loss_reads_the_learned_mask_of_a_share():
    scores = SCORES.clone().requires_grad_()
    mask = torch.tensor([True, True, False, False, False, True, False, False, False, True])
    learned = select_keypoints(scores, share=0.28)  # {1, 3, 5}
    loss = keypoint_iou_loss(scores, mask, learned)
    # a = 0.45 at 1, 0.45 at 3, 0.48 at 5; inter = 0.45 + 0.48 = 0.93; union = 1 + 1 + 0.45 + 1 + 1
    # = 4.45
    assert float(loss.detach()) == pytest.approx(-0.93 / 4.45)
    loss.backward()
    g = scores.grad.tolist()
    assert g[1] == pytest.approx(-1 / 4.45) and g[5] == pytest.approx(
        -1 / 4.45
    )  # in K_P and the mask: up
    assert g[3] == pytest.approx(0.93 / 4.45**2)  # in K_P, outside the mask: down
    assert [g[i] for i in (0, 2, 4, 6, 7, 8, 9)] == [0.0] * 7  # not in K_P: no gradient


def test_official_mse_loss_by_hand():
    scores = torch.tensor([1.0, 0.5, 0.0])
    m1 = torch.tensor([True, False, False])
    m3 = torch.tensor([True, True, False])
    loss = keypoint_mse_loss(scores, [m1, m3])
    assert float(loss.detach()) == pytest.approx((0 + 0.25 + 0) / 3 + (0 + 0.25 + 0) / 3)
    assert float(keypoint_mse_loss(scores[:0], [m1[:0]])) == 0.0


def test_keypoint_quality_precision_recall_count():
    scores = torch.tensor([0.9, 0.8, 0.5, 0.7, 0.95])
    d2 = torch.tensor([1.0, 20.0, 4.0, 8.0, float("inf")])  # r = 3 px: points 0, 2, 3 are GT
    q = keypoint_quality(scores, d2, score_threshold=0.67, radius_px=3.0)
    # learned = {0, 1, 3, 4}; GT = {0, 2, 3}; hits = {0, 3}
    assert q == {"key_precision": 0.5, "key_recall": pytest.approx(2 / 3), "key_count": 4.0}
    none = keypoint_quality(scores, d2, score_threshold=0.99, radius_px=3.0)
    assert (
        math.isnan(none["key_precision"]) and none["key_recall"] == 0.0 and none["key_count"] == 0.0
    )
    assert math.isnan(keypoint_quality(scores, d2 * 0 + 100, 0.5, 3.0)["key_recall"])
    # the learned set given as K_P's mask (a share of the cloud): {1, 2, 4}; GT {0, 2, 3}; hits {2}
    by_mask = keypoint_quality(
        scores, d2, torch.tensor([False, True, True, False, True]), radius_px=3.0
    )
    assert by_mask == {
        "key_precision": pytest.approx(1 / 3),
        "key_recall": pytest.approx(1 / 3),
        "key_count": 3.0,
    }
