"""The GT pixel-point pair rule (2D3D-MATR, DESIGN 4), in one place.

A pixel ``u`` with depth ``z_u`` and a camera-frame point ``x`` are a GT pair iff

    |backproject(u, z_u) - x| < radius_3d (m),   |u - pi(x)| < radius_2d (px),   z_u > 0,   x_z > 0.

- :func:`is_gt_pair` is the rule on given distances (numpy or torch, elementwise or broadcast).
  ``data/pairs.py`` applies it to its candidates, the mutual 3D nearest neighbours (their kd-tree
  distances).
- :func:`pixel_point_distances` gives the dense distances of M pixels to N points (torch) as
  :class:`PixelPointDistances`; :meth:`PixelPointDistances.gt_pairs` is the rule on every pair
  (+BPnPNet's GT correspondence matrix); MATR's fine circle loss takes its positives (the rule with
  its own radii; its pixels and points are GT pairs already, both depths positive) and negatives
  (``dist_3d > r3`` or ``dist_2d > r2``) from the same distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from mincd_bench.geometry.camera import apply_transform, backproject, project


def is_gt_pair(
    dist_3d, dist_2d, radius_3d: float, radius_2d: float, pixel_depth=None, point_depth=None
):
    """Bool: ``dist_3d < radius_3d`` and ``dist_2d < radius_2d``, and, where given,
    ``pixel_depth > 0`` (a pixel without depth has no pair) and ``point_depth > 0`` (nor a point
    behind the camera).

    Arrays broadcast against each other (numpy or torch alike).
    """
    out = (dist_3d < radius_3d) & (dist_2d < radius_2d)
    if pixel_depth is not None:
        out = out & (pixel_depth > 0)
    if point_depth is not None:
        out = out & (point_depth > 0)
    return out


@dataclass
class PixelPointDistances:
    """Distances of ``M`` pixels to ``N`` points.

    Attributes:
        dist_3d: ``(M, N)`` m, from each pixel's back-projection to each camera-frame point.
        dist_2d: ``(M, N)`` px, from each pixel to each point's projection.
        pixel_depth: ``(M,)`` m, the depth read at each pixel (0 = none).
        point_depth: ``(N,)`` m, each point's camera-frame z.
    """

    dist_3d: Tensor
    dist_2d: Tensor
    pixel_depth: Tensor
    point_depth: Tensor

    def gt_pairs(self, radius_3d: float, radius_2d: float) -> Tensor:
        """``(M, N)`` bool: the GT pair rule (module docstring) on every pixel-point pair."""
        return is_gt_pair(
            self.dist_3d,
            self.dist_2d,
            radius_3d,
            radius_2d,
            self.pixel_depth[:, None],
            self.point_depth[None, :],
        )


def pixel_point_distances(
    pixels: Tensor, depth: Tensor, points: Tensor, cloud_to_camera: Tensor, intrinsics: Tensor
) -> PixelPointDistances:
    """Dense distances (exact per pair, ``torch.cdist`` without the matmul shortcut), in
    ``points.dtype``.

    Args: ``pixels (M, 2)`` (u, v) integer-valued; ``depth (H, W)`` m (0 = none); ``points (N, 3)``
    cloud frame; ``cloud_to_camera (4, 4)``; ``intrinsics (3, 3)``.
    """
    dtype = points.dtype
    u, v = pixels[:, 0].long(), pixels[:, 1].long()
    z = depth[v, u].to(dtype)
    k = intrinsics.to(dtype)
    pix = pixels.to(dtype)
    img_pts = backproject(pix, z, k)
    cam = apply_transform(points, cloud_to_camera.to(dtype))
    proj, cam_z = project(cam, k)
    d3 = torch.cdist(img_pts, cam, compute_mode="donot_use_mm_for_euclid_dist")
    d2 = torch.cdist(pix, proj, compute_mode="donot_use_mm_for_euclid_dist")
    return PixelPointDistances(d3, d2, z, cam_z)
