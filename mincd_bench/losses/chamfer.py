"""L_Chamfer (paper Eq. 11 on keypoints, Eq. 12/16): 2D keypoints vs the projected 3D keypoints.

``L = sum_{q in K_I} min_{p in K_P} ||q - pi(T p)||^2 +
sum_{p in K_P} min_{q in K_I} ||q - pi(T p)||^2``

in px^2, with ``T`` the pose head's ``cloud_to_camera`` (the inner ``min_T`` of Eq. 16 is
amortised by the head) and ``pi`` the pinhole projection. ``squared=False, reduction="mean"``
is the official demo's variant (mean of unsquared distances per direction). Nearest neighbours
come from :func:`mincd_bench.geometry.chamfer.chamfer_distance` (memory-bounded; the gradient is
that of the distance to the selected neighbour).

The projection is undefined for points at or behind the camera: 3D keypoints with camera depth
``z <= min_depth`` (m) are left out of both directions. The loss is exactly 0, still attached to
the graph of ``cloud_to_camera``, when K_I is empty or no 3D keypoint is in front of the camera.
"""

from __future__ import annotations

from torch import Tensor

from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, project
from mincd_bench.geometry.chamfer import chamfer_distance
from mincd_bench.losses.zero import attached_zero


def projected_chamfer_loss(
    keypoints_2d: Tensor,
    keypoints_3d: Tensor,
    cloud_to_camera: Tensor,
    intrinsics: Tensor,
    *,
    squared: bool = True,
    reduction: str = "sum",
    min_depth: float = 1e-3,
) -> Tensor:
    """Eq. 11 between ``keypoints_2d (M, 2)`` px (u, v) and ``pi(T keypoints_3d (N, 3))``.

    Args:
        cloud_to_camera: ``(4, 4)`` T (differentiable); intrinsics ``(3, 3)``.
        squared, reduction: ``True, "sum"`` = Eq. 11; ``False, "mean"`` = the official demo.
        min_depth: 3D keypoints with camera z <= this (m) are left out.

    Returns a scalar in the dtype of ``cloud_to_camera``.
    """
    if (
        keypoints_2d.ndim != 2
        or keypoints_2d.shape[-1] != 2
        or keypoints_3d.ndim != 2
        or keypoints_3d.shape[-1] != 3
    ):
        raise InputError(
            "losses.chamfer.projected_chamfer_loss",
            f"expected (M, 2) and (N, 3), got {tuple(keypoints_2d.shape)} and "
            f"{tuple(keypoints_3d.shape)}",
        )
    dtype = cloud_to_camera.dtype
    zero = attached_zero(cloud_to_camera)
    if keypoints_2d.shape[0] == 0 or keypoints_3d.shape[0] == 0:
        return zero
    cam = apply_transform(keypoints_3d.to(dtype), cloud_to_camera)
    front = cam[:, 2].detach() > min_depth
    if not front.any():
        return zero
    pix, _ = project(cam[front], intrinsics.to(dtype))
    return chamfer_distance(keypoints_2d.to(dtype), pix, squared=squared, reduction=reduction)
