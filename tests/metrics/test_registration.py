import json
import math

import numpy as np
import pytest

from mincd_bench.geometry.camera import apply_transform, make_transform, project
from mincd_bench.geometry.ransac import ransac_pnp
from mincd_bench.metrics.protocol import RegistrationMetrics, aggregate
from mincd_bench.metrics.registration import (
    PairMetrics,
    evaluate_pair,
    inlier_mask,
    pose_errors,
    rotation_error_deg,
)

K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])


def rot_z(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def test_inlier_mask_hand_computed():
    # constant depth 2 m; identity pose; pixel (32, 24) back-projects to (0, 0, 2)
    depth = np.full((48, 64), 2.0)
    points = np.array([[0.0, 0, 2.0], [0.04, 0, 2.0], [0.06, 0, 2.0], [0, 0, 2.0], [0, 0, 2.0]])
    pixels = np.array([[32, 24], [32, 24], [32, 24], [100, 24], [32, 24]], dtype=float)
    depth[24, 32] = 2.0
    mask = inlier_mask(points, pixels, depth, K, np.eye(4), 0.05)
    # 0: exact; 1: 4 cm off -> inlier; 2: 6 cm off -> outlier; 3: outside image; 4: exact
    assert mask.tolist() == [True, True, False, False, True]
    depth[24, 32] = 0.0  # no depth -> outlier
    assert not inlier_mask(points[:1], pixels[:1], depth, K, np.eye(4), 0.05)[0]


def test_pose_errors_hand_computed():
    gt = np.eye(4)
    est = make_transform(rot_z(10.0), np.array([0.03, 0.04, 0.0]))
    fragment = np.zeros((5, 3))  # all at the origin: RMSE = |t| = 0.05
    rmse, rre, rte = pose_errors(est, gt, fragment)
    assert rmse == pytest.approx(0.05)
    assert rre == pytest.approx(10.0)
    assert rte == pytest.approx(0.05)
    assert rotation_error_deg(rot_z(180.0), np.eye(3)) == pytest.approx(180.0)


def _problem(rng, n=200):
    gt = make_transform(rot_z(7.0), np.array([0.1, -0.05, 0.2]))
    cam = np.stack([rng.uniform(-1, 1, n), rng.uniform(-0.8, 0.8, n), rng.uniform(2, 4, n)], 1)
    pts = apply_transform(cam, np.linalg.inv(gt))
    pix, _ = project(cam, K)
    return gt, pts, pix


def test_ransac_recovers_exact_pose_and_is_seeded():
    rng = np.random.default_rng(0)
    gt, pts, pix = _problem(rng)
    pix_noisy = pix.copy()
    pix_noisy[:60] = rng.uniform(0, 64, (60, 2))  # 30 % outliers
    a = ransac_pnp(pts, pix_noisy, K, iterations=2000, reprojection_px=1.0, seed=3)
    b = ransac_pnp(pts, pix_noisy, K, iterations=2000, reprojection_px=1.0, seed=3)
    assert a.success and np.allclose(a.cloud_to_camera, gt, atol=1e-6)
    assert np.array_equal(a.cloud_to_camera, b.cloud_to_camera) and np.array_equal(
        a.inliers, b.inliers
    )
    assert a.inliers[60:].all()


def test_ransac_fewer_than_four_is_failure():
    assert not ransac_pnp(np.zeros((3, 3)), np.zeros((3, 2)), K).success


def test_evaluate_pair_oracle_and_failure():
    rng = np.random.default_rng(1)
    gt, pts, pix = _problem(rng)
    depth = np.zeros((48, 64))
    cam = apply_transform(pts, gt)
    uv = np.rint(pix).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < 64) & (uv[:, 1] >= 0) & (uv[:, 1] < 48)
    depth[uv[ok, 1], uv[ok, 0]] = cam[ok, 2]
    m = evaluate_pair(
        pts[ok], pix[ok], pts, depth, K, gt, scene="a", pair_id="0", ransac_iterations=1000
    )
    assert m.rmse < 1e-6 and m.num_corr == ok.sum()
    assert m.ir > 0.9  # rounding the pixel for the depth lookup moves a point by < 5 cm here
    bad = evaluate_pair(pts[:2], pix[:2], pts, depth, K, gt, scene="a", pair_id="1")
    assert math.isinf(bad.rmse) and math.isinf(bad.rre)


def test_aggregate_per_scene_then_mean_hand_computed():
    inf = float("inf")
    pairs = [
        PairMetrics("a", "0", 10, 0.5, 0.2, 0.01, 1.0, 0.01),
        PairMetrics("a", "1", 10, 0.05, 0.4, 0.07, 3.0, 0.03),
        PairMetrics("a", "2", 0, 0.0, float("nan"), inf, inf, inf),
        PairMetrics("b", "3", 10, 0.3, 0.6, 0.2, 9.0, 0.2),
    ]
    per_scene, mean = aggregate(pairs, 0.1, (0.05, 0.1))
    a, b = per_scene["a"], per_scene["b"]
    assert a["IR"] == pytest.approx(0.55 / 3) and a["FMR"] == pytest.approx(1 / 3)
    assert a["RR@0.05"] == pytest.approx(1 / 3) and a["RR@0.1"] == pytest.approx(2 / 3)
    assert (
        a["PIR"] == pytest.approx(0.3)
        and a["RRE"] == pytest.approx(1.0)
        and a["RTE"] == pytest.approx(0.01)
    )
    assert b["RR@0.1"] == 0.0 and math.isnan(b["RRE"])
    # scene means, not pair means: IR = (0.55/3 + 0.3) / 2
    assert mean["IR"] == pytest.approx((0.55 / 3 + 0.3) / 2)
    assert mean["RR@0.1"] == pytest.approx((2 / 3 + 0) / 2)
    assert mean["RRE"] == pytest.approx(1.0)  # b has no registered pair: skipped
    assert mean["pairs"] == 4


def test_torchmetric_matches_aggregate():
    pairs = [
        PairMetrics("a", "0", 5, 0.5, 0.1, 0.01, 1.0, 0.01),
        PairMetrics("b", "1", 5, 0.2, 0.3, 0.5, 5.0, 0.4),
    ]
    metric = RegistrationMetrics(["a", "b"])
    for p in pairs:
        metric.update(p)
    assert json.dumps(metric.compute()) == json.dumps(aggregate(pairs))  # NaN-aware equality
    with pytest.raises(KeyError):
        metric.update(PairMetrics("c", "2", 1, 0, 0, 0, 0, 0))


def test_rotation_error_robust_to_slightly_non_orthonormal_gt():
    gt = np.eye(3) * (1 - 3e-4)  # like a 7-Scenes pose: scale off by 3e-4, no rotation
    assert rotation_error_deg(np.eye(3), gt) < 1e-6
    assert rotation_error_deg(rot_z(1.0), np.eye(3)) == pytest.approx(1.0)


def test_ir_counts_only_matches_whose_pixel_has_depth():
    # official evaluate_fine_matching: matches on pixels without depth are dropped before the mean
    depth = np.full((48, 64), 2.0)
    depth[10, 5] = 0.0
    points = np.array([[0.0, 0, 2.0], [0.0, 0, 2.0], [0.06, 0, 2.0]])
    pixels = np.array([[32, 24], [5, 10], [32, 24]], dtype=float)  # inlier, no depth, outlier
    m = evaluate_pair(
        points, pixels, points, depth, K, np.eye(4), scene="s", pair_id="p", ransac_iterations=10
    )
    assert m.ir == pytest.approx(0.5)  # 1 inlier of the 2 with depth (the old rule: 1 of 3)
    assert m.num_corr == 3
    none = evaluate_pair(
        points[1:2],
        pixels[1:2],
        points,
        depth,
        K,
        np.eye(4),
        scene="s",
        pair_id="p",
        ransac_iterations=10,
    )
    assert none.ir == 0.0  # nothing with depth: 0, as the official nan_to_num
