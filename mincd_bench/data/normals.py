"""Image surface normals: the normal-map file layout, normals from a depth map, and their checks.

+MinCD-Net's image input has surface normals beside RGB (the paper predicts them with DSINE, whose
weights this project cannot download). ``data.image_normals`` picks the source (config comment):

- ``none``: no normals (MATR's inputs; with ``model.inputs=paper`` the normal channels are zero);
- ``precomputed``: a normal map per frame, produced elsewhere (e.g. with DSINE), in the layout
  below;
- ``rendered``: the synthetic stand-in's exact normal maps, when its render has them (same layout);
- ``depth``: normals of the frame's own depth (:func:`depth_normals`).

``rendered`` and ``depth`` are idealised estimators (exact geometry, or the query's own depth):
upper bounds on what an RGB-only estimator such as DSINE gives.

**Layout** of a normal map: ``frame-XXXXXX.normal.png`` beside ``frame-XXXXXX.color.{png,jpg}``, a
16-bit 3-channel PNG of the colour image's size. Channels (R, G, B) = (x, y, z) of the unit normal
in the camera frame (x right, y down, z forward, OpenCV), each stored as
``round((n + 1) / 2 * 65535)``; a pixel of three zeros has no normal. Normals face the camera
(``n . ray <= 0``). ``data prepare`` links a map it finds beside a frame into the prepared folder
(``image_normal_file`` of the entry).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mincd_bench.errors import InputError

SOURCES = ("none", "precomputed", "rendered", "depth")
SCALE = 65535.0
UNIT_TOLERANCE = 2e-3  # |len - 1| allowed by the 16-bit quantisation (worst case ~5e-5 per channel)
FACING_TOLERANCE = 0.02  # a normal with cos(normal, ray) above this faces away from the camera
# depth normals: neighbours differing by more than this share of the depth are a jump
DEPTH_JUMP = 0.05


def normal_map_path(color_file: str | Path) -> Path:
    """``frame-000042.color.jpg`` -> ``frame-000042.normal.png`` (same folder); any other name ->
    its stem (up to the first dot) + ``.normal.png``."""
    color_file = Path(color_file)
    stem = color_file.name.split(".")[0]
    return color_file.with_name(f"{stem}.normal.png")


def encode_normals(normals: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` float unit normals (0 = none) -> ``(H, W, 3)`` uint16 in the PNG's BGR
    order."""
    valid = np.linalg.norm(normals, axis=-1) > 0
    q = np.clip(np.round((normals + 1.0) / 2.0 * SCALE), 1, SCALE).astype(np.uint16)
    q[~valid] = 0
    return q[..., ::-1].copy()


def decode_normals(raw: np.ndarray) -> np.ndarray:
    """:func:`encode_normals` undone: ``(H, W, 3)`` uint16 BGR -> float32 (x, y, z), 0 where
    none."""
    rgb = raw[..., ::-1].astype(np.float32)
    normals = rgb / SCALE * 2.0 - 1.0
    normals[(raw == 0).all(-1)] = 0.0
    return normals


def write_normal_map(path: str | Path, normals: np.ndarray) -> None:
    from mincd_bench.atomic import atomic_write_bytes

    ok, buf = cv2.imencode(".png", encode_normals(normals))
    if not ok:
        raise InputError(path, "could not encode the normal map as PNG")
    atomic_write_bytes(Path(path), buf.tobytes())


def read_normal_map(path: str | Path) -> np.ndarray:
    """A normal map file -> ``(H, W, 3)`` float32 camera-frame normals (0 = none); InputError if it
    is not a 16-bit 3-channel PNG."""
    path = Path(path)
    if not path.is_file():
        raise InputError(
            path,
            "expected a normal map (frame-XXXXXX.normal.png, 16-bit RGB, camera frame) beside "
            "the frame; data.image_normals=precomputed needs one per image",
        )
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 3 or raw.shape[2] != 3 or raw.dtype != np.uint16:
        found = "an unreadable file" if raw is None else f"{raw.dtype} of shape {raw.shape}"
        raise InputError(path, f"expected a 16-bit 3-channel PNG normal map, found {found}")
    return decode_normals(raw)


def resize_normals(normals: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``(H, W, 3)`` normals -> ``(h, w, 3)``: area-averaged and renormalised; a pixel whose area
    holds a pixel without a normal has none."""
    h, w = size
    if normals.shape[:2] == (h, w):
        return normals
    valid = (np.linalg.norm(normals, axis=-1) > 0).astype(np.float32)
    mean = cv2.resize(normals, (w, h), interpolation=cv2.INTER_AREA)
    full = cv2.resize(valid, (w, h), interpolation=cv2.INTER_AREA) > 1.0 - 1e-6
    norm = np.linalg.norm(mean, axis=-1, keepdims=True)
    out = np.where(full[..., None] & (norm > 0), mean / np.where(norm > 0, norm, 1.0), 0.0)
    return out.astype(np.float32)


def pixel_rays(size: tuple[int, int], intrinsics: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` rays ``K^-1 (u, v, 1)`` of every pixel."""
    h, w = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    k = np.asarray(intrinsics, np.float64)
    return np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], axis=-1)


def depth_normals(depth: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals ``(H, W, 3)`` float32 of a depth map ``(H, W)`` m (0 = invalid).

    At each pixel with valid depth and valid left/right and up/down neighbours (none more than
    ``DEPTH_JUMP`` x depth away): the cross product of the central differences of the
    back-projected points, turned towards the camera; elsewhere 0."""
    depth = np.asarray(depth, np.float64)
    points = pixel_rays(depth.shape, intrinsics) * depth[..., None]
    out = np.zeros(depth.shape + (3,), np.float64)
    z = depth[1:-1, 1:-1]
    left, right, up, down = depth[1:-1, :-2], depth[1:-1, 2:], depth[:-2, 1:-1], depth[2:, 1:-1]
    ok = (z > 0) & (left > 0) & (right > 0) & (up > 0) & (down > 0)
    for n in (left, right, up, down):
        ok &= np.abs(n - z) <= DEPTH_JUMP * z
    du = points[1:-1, 2:] - points[1:-1, :-2]
    dv = points[2:, 1:-1] - points[:-2, 1:-1]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    ok &= norm[..., 0] > 0
    n = n / np.where(norm > 0, norm, 1.0)
    flip = (n * points[1:-1, 1:-1]).sum(-1) > 0
    n[flip] *= -1.0
    out[1:-1, 1:-1] = np.where(ok[..., None], n, 0.0)
    return out.astype(np.float32)


def check_normal_map(
    normals: np.ndarray, size: tuple[int, int], intrinsics: np.ndarray, where
) -> dict[str, float]:
    """InputError unless a decoded normal map is of ``size`` (H, W), unit length where set and
    facing the camera; returns ``{"pixels": n set, "max_unit_error": .., "max_facing_cos": ..}``."""
    if normals.shape[:2] != tuple(size):
        raise InputError(
            where,
            f"expected a normal map of the image's size {tuple(size)[::-1]} (w, h), "
            f"found {normals.shape[1::-1]}",
        )
    length = np.linalg.norm(normals, axis=-1)
    valid = length > 0
    if not valid.any():
        return {"pixels": 0, "max_unit_error": 0.0, "max_facing_cos": -1.0}
    unit_error = float(np.abs(length[valid] - 1.0).max())
    if unit_error > UNIT_TOLERANCE:
        raise InputError(
            where,
            f"expected unit normals (|length - 1| <= {UNIT_TOLERANCE}), found one off by "
            f"{unit_error:.3g}",
        )
    rays = pixel_rays(normals.shape[:2], intrinsics)
    cos = (normals * rays).sum(-1) / np.linalg.norm(rays, axis=-1)
    facing = float(cos[valid].max())
    if facing > FACING_TOLERANCE:
        bad = int((cos[valid] > FACING_TOLERANCE).sum())
        raise InputError(
            where,
            f"expected normals facing the camera (n . ray <= 0), found {bad} pixels facing away "
            f"(cos up to {facing:.3f})",
        )
    return {"pixels": int(valid.sum()), "max_unit_error": unit_error, "max_facing_cos": facing}
