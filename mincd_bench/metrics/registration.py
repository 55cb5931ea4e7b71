"""Per-pair registration metrics of the 2D3D-MATR protocol (DESIGN 7).

IR: share of predicted correspondences whose GT-transformed point lies within ``ir_threshold`` (m)
of its back-projected pixel, over the correspondences whose pixel has valid depth (the official
``evaluate_fine_matching`` drops the others; 0 when none has depth). Pose: RANSAC-PnP on the
correspondences; RMSE over the whole fragment between the GT- and the estimate-transformed points;
RRE (deg) / RTE (m) of the estimate.

The RMSE needs the fragment only through its mean and covariance (:class:`FragmentMoments`):
``mean ||A p + d||^2 = tr(A C A^T) + ||A mu + d||^2`` with ``A = R_est - R_gt``,
``d = t_est - t_gt``, two non-negative terms (no cancellation). Scoring is split in two so that a
run's saved correspondences (:mod:`mincd_bench.metrics.correspondences`) are rescored by the same
code the test ran: :func:`evaluate_pair` reads the depth at each match pixel and the fragment's
moments, then :func:`score_correspondences` does the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from mincd_bench.geometry.camera import apply_transform, backproject
from mincd_bench.geometry.ransac import ransac_pnp


@dataclass
class PairMetrics:
    """Metrics of one image/fragment pair. ``rmse``/``rre``/``rte`` are inf when the pose failed."""

    scene: str
    pair_id: str
    num_corr: int
    ir: float
    pir: float
    rmse: float
    rre: float
    rte: float


def pixel_depth(pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """``(K,)`` depth (m) at the nearest pixel of each ``(u, v)``; 0 outside the image."""
    h, w = depth.shape
    uv = np.rint(pixels).astype(np.int64).reshape(-1, 2)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    z = np.zeros(len(uv))
    z[inside] = depth[uv[inside, 1], uv[inside, 0]]
    return z


def valid_depth_mask(pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: the pixel lies in the image and has depth (the official IR keeps only
    these)."""
    return pixel_depth(pixels, depth) > 0


def inlier_mask(
    points: np.ndarray,
    pixels: np.ndarray,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    cloud_to_camera: np.ndarray,
    threshold: float,
) -> np.ndarray:
    """``(K,)`` bool: ``|| T_gt p - backproject(q, depth[q]) || < threshold`` (m).

    points ``(K, 3)`` cloud frame; pixels ``(K, 2)`` (u, v), read at the nearest pixel of ``depth
    (H, W)`` metres; a pixel outside the image or without depth is an outlier.
    """
    return inlier_mask_at(
        points, pixels, pixel_depth(pixels, depth), intrinsics, cloud_to_camera, threshold
    )


def inlier_mask_at(
    points: np.ndarray,
    pixels: np.ndarray,
    pixel_z: np.ndarray,
    intrinsics: np.ndarray,
    cloud_to_camera: np.ndarray,
    threshold: float,
) -> np.ndarray:
    """:func:`inlier_mask` with the depth already read at each pixel (``pixel_z (K,)`` m, 0 =
    none)."""
    z = np.asarray(pixel_z, dtype=np.float64).reshape(-1)
    valid = z > 0
    img_points = backproject(pixels.astype(np.float64), z, intrinsics.astype(np.float64))
    pcd_points = apply_transform(points.astype(np.float64), cloud_to_camera.astype(np.float64))
    dist = np.linalg.norm(img_points - pcd_points, axis=1)
    return valid & (dist < threshold)


def rotation_error_deg(r_est: np.ndarray, r_gt: np.ndarray) -> float:
    """Geodesic angle between two rotations, degrees.

    ``atan2(|axis part|, cos part)`` of ``R_est^T R_gt``: exact for rotations and, unlike
    ``acos((tr - 1) / 2)``, not inflated near 0 by a slightly non-orthonormal GT (7-Scenes poses
    deviate from SO(3) by ~3e-4, which acos turns into ~1.3 deg).
    """
    rel = r_est.T @ r_gt
    sin = 0.5 * np.linalg.norm(
        [rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]
    )
    cos = 0.5 * (np.trace(rel) - 1.0)
    return math.degrees(math.atan2(sin, cos))


@dataclass(frozen=True)
class FragmentMoments:
    """What the RMSE needs of a fragment: ``mean (3,)`` and ``cov (3, 3)``
    (``mean((p - mu)(p - mu)^T)``), float64."""

    mean: np.ndarray
    cov: np.ndarray

    @classmethod
    def of(cls, fragment) -> FragmentMoments:
        pts = _np(fragment).reshape(-1, 3)
        mu = pts.mean(axis=0)
        centred = pts - mu
        return cls(mu, centred.T @ centred / len(pts))

    def rmse(self, estimate: np.ndarray, gt: np.ndarray) -> float:
        """``sqrt(mean ||T_est p - T_gt p||^2)`` over the fragment."""
        a = estimate[:3, :3] - gt[:3, :3]
        d = estimate[:3, 3] - gt[:3, 3]
        offset = a @ self.mean + d
        return float(
            np.sqrt(max(float(np.trace(a @ self.cov @ a.T)), 0.0) + float(offset @ offset))
        )


def pose_errors(estimate: np.ndarray, gt: np.ndarray, fragment) -> tuple[float, float, float]:
    """``(rmse m, rre deg, rte m)`` of ``estimate`` vs ``gt`` (both cloud_to_camera) on ``fragment``
    (``(N, 3)`` points or their :class:`FragmentMoments`)."""
    moments = fragment if isinstance(fragment, FragmentMoments) else FragmentMoments.of(fragment)
    rmse = moments.rmse(np.asarray(estimate, dtype=np.float64), np.asarray(gt, dtype=np.float64))
    rre = rotation_error_deg(estimate[:3, :3], gt[:3, :3])
    rte = float(np.linalg.norm(estimate[:3, 3] - gt[:3, 3]))
    return rmse, rre, rte


def _np(x) -> np.ndarray:
    return (
        x.detach().cpu().double().numpy()
        if isinstance(x, torch.Tensor)
        else np.asarray(x, dtype=np.float64)
    )


def evaluate_pair(
    corr_points,
    corr_pixels,
    fragment,
    depth,
    intrinsics,
    cloud_to_camera,
    *,
    scene: str,
    pair_id: str,
    ir_threshold: float = 0.05,
    ransac_iterations: int = 50000,
    ransac_reprojection_px: float = 8.0,
    ransac_seed: int = 0,
    pir: float = float("nan"),
    estimate=None,
) -> PairMetrics:
    """All per-pair metrics from predicted correspondences.

    Args:
        corr_points ``(K, 3)`` cloud frame; corr_pixels ``(K, 2)`` (u, v); fragment ``(N, 3)`` (for
        RMSE); depth ``(H, W)`` m; intrinsics ``(3, 3)``; cloud_to_camera ``(4, 4)`` GT.
        pir: the patch inlier ratio if the method has patches (NaN otherwise).
        estimate: a ``(4, 4)`` pose to score instead of running RANSAC (e.g. a pose head); None =
            RANSAC.
    """
    pix = _np(corr_pixels).reshape(-1, 2)
    return score_correspondences(
        corr_points,
        pix,
        pixel_depth(pix, _np(depth)),
        FragmentMoments.of(fragment),
        intrinsics,
        cloud_to_camera,
        scene=scene,
        pair_id=pair_id,
        ir_threshold=ir_threshold,
        ransac_iterations=ransac_iterations,
        ransac_reprojection_px=ransac_reprojection_px,
        ransac_seed=ransac_seed,
        pir=pir,
        estimate=estimate,
    )[0]


def score_correspondences(
    corr_points,
    corr_pixels,
    pixel_z,
    moments: FragmentMoments,
    intrinsics,
    cloud_to_camera,
    *,
    scene: str,
    pair_id: str,
    ir_threshold: float = 0.05,
    ransac_iterations: int = 50000,
    ransac_reprojection_px: float = 8.0,
    ransac_seed: int = 0,
    pir: float = float("nan"),
    estimate=None,
) -> tuple[PairMetrics, np.ndarray | None]:
    """:func:`evaluate_pair` from what a run saves of a pair: ``(metrics, the scored pose)``.

    ``pixel_z (K,)``: the depth (m, 0 = none) at each match pixel; ``moments``: the fragment's. The
    pose is ``estimate`` when given, else RANSAC-PnP's (None when it failed).
    """
    pts, pix = _np(corr_points).reshape(-1, 3), _np(corr_pixels).reshape(-1, 2)
    z = _np(pixel_z).reshape(-1)
    k, gt = _np(intrinsics), _np(cloud_to_camera)
    num = len(pts)
    with_depth = z > 0  # official: IR over the matches whose pixel has depth
    ir = (
        float(
            inlier_mask_at(
                pts[with_depth], pix[with_depth], z[with_depth], k, gt, ir_threshold
            ).mean()
        )
        if with_depth.any()
        else 0.0
    )
    if estimate is None:
        estimate = ransac_pnp(
            pts, pix, k, ransac_iterations, ransac_reprojection_px, ransac_seed
        ).cloud_to_camera
    if estimate is None or not np.all(np.isfinite(_np(estimate))):
        rmse = rre = rte = float("inf")
    else:
        rmse, rre, rte = pose_errors(_np(estimate), gt, moments)
    return PairMetrics(
        scene, pair_id, num, ir, pir, rmse, rre, rte
    ), None if estimate is None else _np(estimate)
