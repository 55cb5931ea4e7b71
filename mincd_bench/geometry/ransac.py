"""The test-time pose estimator of the 2D3D-MATR protocol: OpenCV's RANSAC-PnP (P3P), seeded."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mincd_bench.geometry.camera import make_transform


@dataclass
class RansacPose:
    """Result of :func:`ransac_pnp`.

    Attributes:
        cloud_to_camera: ``(4, 4)`` float64, or None when RANSAC failed (< 4 correspondences,
            no hypothesis, or a non-finite pose).
        inliers: ``(K,)`` bool mask over the input correspondences (all False on failure).
    """

    cloud_to_camera: np.ndarray | None
    inliers: np.ndarray

    @property
    def success(self) -> bool:
        return self.cloud_to_camera is not None


def ransac_pnp(
    points: np.ndarray,
    pixels: np.ndarray,
    intrinsics: np.ndarray,
    iterations: int = 50000,
    reprojection_px: float = 8.0,
    seed: int = 0,
    confidence: float = 0.99,
) -> RansacPose:
    """``cv2.solvePnPRansac`` with P3P minimal sets, as 2D3D-MATR evaluates.

    Args:
        points: ``(K, 3)`` cloud-frame points (m). pixels: ``(K, 2)`` (u, v). intrinsics:
            ``(3, 3)``.
        iterations / reprojection_px / confidence: RANSAC settings (paper: 50 000, 8 px, 0.99).
        seed: seeds OpenCV's RNG so the estimate is repeatable.
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    pixels = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 2)
    inliers = np.zeros(len(points), dtype=bool)
    if len(points) < 4 or len(points) != len(pixels):
        return RansacPose(None, inliers)
    cv2.setRNGSeed(int(seed))
    try:
        ok, rvec, tvec, idx = cv2.solvePnPRansac(
            points,
            pixels,
            np.asarray(intrinsics, dtype=np.float64),
            None,
            iterationsCount=int(iterations),
            reprojectionError=float(reprojection_px),
            confidence=float(confidence),
            flags=cv2.SOLVEPNP_P3P,
        )
    except cv2.error:
        return RansacPose(None, inliers)
    if not ok or idx is None or not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)):
        return RansacPose(None, inliers)
    inliers[idx.reshape(-1)] = True
    rotation, _ = cv2.Rodrigues(rvec)
    return RansacPose(make_transform(rotation, tvec.reshape(3)), inliers)
