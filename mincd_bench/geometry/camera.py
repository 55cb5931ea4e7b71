"""Rigid transforms and the pinhole camera.

Every function works on torch tensors and on numpy arrays alike (same operators), batch-first
with arbitrary leading dims. Pixels are ``(u, v)`` = (column, row), in pixels, origin at the
centre of the top-left pixel. Transforms are ``(4, 4)`` and named by direction
(``cloud_to_camera`` maps cloud-frame points into the camera frame). Each function checks the
trailing dims of its inputs (as kornia's ``KORNIA_CHECK_SHAPE``): a wrong one is an InputError
naming the function, the argument and the shape it expects.
"""

from __future__ import annotations

import numpy as np
import torch

from mincd_bench.errors import InputError


def _check_shape(where: str, name: str, x, shape: tuple, lead: bool = True) -> None:
    """InputError unless ``x``'s trailing dims are ``shape`` (an int: that size; a str: any size),
    after any leading dims (``lead=False``: none)."""
    found = tuple(np.shape(x))
    fits = (len(found) >= len(shape) if lead else len(found) == len(shape)) and all(
        isinstance(want, str) or want == got
        for want, got in zip(shape, found[len(found) - len(shape) :], strict=False)
    )
    if not fits:
        expected = ", ".join((["..."] if lead else []) + [str(s) for s in shape])
        raise InputError(
            f"geometry.camera.{where}", f"{name} must be ({expected}), got shape {found}"
        )


def _t(x):
    return x.swapaxes(-1, -2)


def _rotate(points, rotation):
    """``rotation (..., 3, 3) @ points (..., N, 3)^T``, transposed back. Written as ``(R P^T)^T``:
    numpy's ``(N, 3) @ (3, 3)`` is several times slower for large N."""
    return _t(rotation @ _t(points))


def apply_transform(points, transform):
    """``points (..., N, 3)``, ``transform (..., 4, 4)`` -> transformed points ``(..., N, 3)``."""
    _check_shape("apply_transform", "points", points, ("N", 3))
    _check_shape("apply_transform", "transform", transform, (4, 4))
    return _rotate(points, transform[..., :3, :3]) + transform[..., None, :3, 3]


def inverse_transform(transform):
    """Inverse of a rigid ``(..., 4, 4)`` transform (uses R^T, never a general inverse)."""
    _check_shape("inverse_transform", "transform", transform, (4, 4))
    rot_t = _t(transform[..., :3, :3])
    trans = -(rot_t @ transform[..., :3, 3:4])[..., 0]
    out = transform * 0
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = trans
    out[..., 3, 3] = 1
    return out


def make_transform(rotation, translation):
    """``rotation (..., 3, 3)``, ``translation (..., 3)`` -> ``(..., 4, 4)``."""
    _check_shape("make_transform", "rotation", rotation, (3, 3))
    _check_shape("make_transform", "translation", translation, (3,))
    if isinstance(rotation, torch.Tensor):
        out = torch.zeros(*rotation.shape[:-2], 4, 4, dtype=rotation.dtype, device=rotation.device)
    else:
        out = np.zeros((*rotation.shape[:-2], 4, 4), dtype=np.result_type(rotation, translation))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1
    return out


def project(points_cam, intrinsics):
    """Camera-frame points ``(..., N, 3)`` (metres) -> ``(pixels (..., N, 2), depth (..., N))``.

    Depth is the z coordinate; pixels of points with z <= 0 are meaningless (check depth > 0).
    """
    _check_shape("project", "points_cam", points_cam, ("N", 3))
    _check_shape("project", "intrinsics", intrinsics, (3, 3))
    z = points_cam[..., 2]
    uvw = _rotate(points_cam, intrinsics)
    safe = z + (z == 0) * 1e-12
    return uvw[..., :2] / safe[..., None], z


def backproject(pixels, depth, intrinsics):
    """Pixels ``(..., N, 2)`` (u, v) with ``depth (..., N)`` (metres) -> camera points
    ``(..., N, 3)``."""
    _check_shape("backproject", "pixels", pixels, ("N", 2))
    _check_shape("backproject", "depth", depth, (np.shape(pixels)[-2],))
    _check_shape("backproject", "intrinsics", intrinsics, (3, 3))
    fx, fy = intrinsics[..., 0, 0], intrinsics[..., 1, 1]
    cx, cy = intrinsics[..., 0, 2], intrinsics[..., 1, 2]
    x = (pixels[..., 0] - cx[..., None]) / fx[..., None] * depth
    y = (pixels[..., 1] - cy[..., None]) / fy[..., None] * depth
    if isinstance(pixels, torch.Tensor):
        return torch.stack([x, y, depth], dim=-1)
    return np.stack([x, y, depth], axis=-1)


def depth_to_points(depth: np.ndarray, intrinsics: np.ndarray):
    """Depth map ``(H, W)`` in metres (0 = invalid) ->
    ``(points (M, 3), pixels (M, 2) int (u, v))``."""
    _check_shape("depth_to_points", "depth", depth, ("H", "W"), lead=False)
    _check_shape("depth_to_points", "intrinsics", intrinsics, (3, 3), lead=False)
    v, u = np.nonzero(depth > 0)
    pixels = np.stack([u, v], axis=1)
    points = backproject(
        pixels.astype(np.float64), depth[v, u].astype(np.float64), intrinsics.astype(np.float64)
    )
    return points, pixels


def scale_intrinsics(intrinsics, sx: float, sy: float):
    """Intrinsics of an image resized by factors ``sx`` (width) and ``sy`` (height).

    Uses the pixel-centre convention: u' = (u + 0.5) * sx - 0.5.
    """
    k = (
        intrinsics.clone()
        if isinstance(intrinsics, torch.Tensor)
        else np.array(intrinsics, dtype=np.float64)
    )
    _check_shape("scale_intrinsics", "intrinsics", k, (3, 3))
    k[..., 0, 0] *= sx
    k[..., 0, 2] = (k[..., 0, 2] + 0.5) * sx - 0.5
    k[..., 1, 1] *= sy
    k[..., 1, 2] = (k[..., 1, 2] + 0.5) * sy - 0.5
    return k
