"""Depth-consistent visibility of cloud points in an RGB-D image: the one rule for "overlap".

A point ``p`` (cloud frame) is *visible* in the image with depth map ``D`` when, moved into the
camera (``T p``, depth ``z``), it is in front (``z > 0``), its projection rounded to the nearest
pixel ``(u, v)`` lies inside the image, that pixel has valid depth (``D[v, u] > 0``), and
``|z - D[v, u]| < tolerance`` (metres). An occluded point (a surface in front of it at its pixel)
or one on a depth hole is not visible.

Used by ``data prepare``'s pair overlap (:mod:`mincd_bench.data.prepare`), MinCD-Net's L_key
overlap mask and Table 5's GT set (:mod:`mincd_bench.losses.keypoint`). Works on numpy arrays
and torch tensors alike (no gradient: the result is a boolean mask).
"""

from __future__ import annotations

import numpy as np
import torch

from mincd_bench.geometry.camera import apply_transform, project


def visible_mask(points, cloud_to_camera, depth, intrinsics, tolerance: float):
    """``points (N, 3)``, ``cloud_to_camera (4, 4)``, ``depth (H, W)`` m (0 = invalid), ``intrinsics
    (3, 3)`` -> ``(N,)`` bool (module docstring). numpy in, numpy out; torch in, torch out."""
    is_torch = isinstance(points, torch.Tensor)
    if is_torch:
        with torch.no_grad():
            dtype = points.dtype
            pixels, z = project(
                apply_transform(points, cloud_to_camera.to(dtype)), intrinsics.to(dtype)
            )
    else:
        pixels, z = project(apply_transform(points, cloud_to_camera), intrinsics)
    u, v = pixels[:, 0].round(), pixels[:, 1].round()
    h, w = depth.shape
    inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    if is_torch:
        ok = torch.zeros(points.shape[0], dtype=torch.bool, device=points.device)
        idx = torch.nonzero(inside).flatten()
        d = depth[v[idx].long(), u[idx].long()].to(z.dtype)
    else:
        ok = np.zeros(len(points), bool)
        idx = np.flatnonzero(inside)
        d = depth[v[idx].astype(np.int64), u[idx].astype(np.int64)]
    ok[idx] = (d > 0) & (abs(z[idx] - d) < tolerance)
    return ok
