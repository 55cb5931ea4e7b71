"""Readers for the files every RGB-D release is made of: depth PNGs, images, poses, intrinsics.

Each reader checks what it reads and raises :class:`~mincd_bench.errors.InputError` naming the
file and what was expected, so the CLI can print one line instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mincd_bench.errors import InputError

RIGID_TOL = 1e-3  # |R^T R - I| and |det R - 1| above this -> not a rotation


def require_file(path: str | Path, what: str) -> Path:
    """Returns ``Path(path)`` if it is an existing file, else InputError
    ``"<path>: expected <what>"``."""
    path = Path(path)
    if not path.is_file():
        found = "a folder" if path.is_dir() else "nothing"
        raise InputError(path, f"expected {what} (file), found {found}")
    return path


def require_dir(path: str | Path, what: str) -> Path:
    """Returns ``Path(path)`` if it is an existing folder, else InputError
    ``"<path>: expected <what>"``."""
    path = Path(path)
    if not path.is_dir():
        found = "a file" if path.is_file() else "nothing"
        raise InputError(path, f"expected {what} (folder), found {found}")
    return path


def _imread(path: str | Path, flags: int, what: str) -> np.ndarray:
    path = require_file(path, what)
    # np.fromfile + imdecode: works for any path, and a truncated / non-image file gives None
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, flags) if data.size else None
    if image is None:
        raise InputError(path, f"expected {what}, file is not a readable image")
    return image


def read_depth(
    path: str | Path,
    scale: float = 1000.0,
    invalid: tuple[int, ...] = (0, 65535),
    max_depth: float = 6.0,
) -> np.ndarray:
    """16-bit single-channel depth PNG -> ``(H, W)`` float32 metres, 0 = invalid.

    Args:
        scale: raw units per metre (1000: millimetres).
        invalid: raw values meaning "no depth" (7-Scenes: 65535; other releases: 0).
        max_depth: depths beyond this many metres become 0.
    """
    raw = _imread(path, cv2.IMREAD_UNCHANGED, "a 16-bit single-channel depth PNG")
    if raw.ndim != 2 or raw.dtype != np.uint16:
        shape = "x".join(map(str, raw.shape))
        raise InputError(
            path, f"expected a 16-bit single-channel depth PNG, found {raw.dtype} {shape}"
        )
    bad = np.zeros(raw.shape, bool)
    for value in invalid:  # a comparison per value: ~10x faster than np.isin on a frame
        bad |= raw == value
    depth = raw.astype(np.float32) / np.float32(scale)
    depth[bad | (depth > max_depth)] = 0.0
    return depth


def _resize(image: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    if size is None or tuple(image.shape[:2]) == tuple(size):
        return image
    h, w = size
    interp = cv2.INTER_AREA if h < image.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(image, (int(w), int(h)), interpolation=interp)


def resize_depth(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Depth ``(H0, W0)`` -> ``(H, W)`` by the source pixel nearest each target pixel's centre.

    Consistent with :func:`~mincd_bench.geometry.camera.scale_intrinsics` (pixel centres): target
    pixel ``i`` covers source ``[i s, (i + 1) s)``, ``s = H0 / H``, and reads source pixel
    ``floor((i + 0.5) s)`` (for s = 4: pixel 4i + 2, 0.5 source px from the exact centre 4i + 1.5;
    ``cv2.INTER_NEAREST`` reads 4i, 1.5 source px = 0.375 target px off). Depth is never blended
    (averaging across a depth edge would invent points between the surfaces).
    """
    h, w = int(size[0]), int(size[1])
    h0, w0 = depth.shape[:2]
    if (h0, w0) == (h, w):
        return depth
    rows = np.minimum(np.floor((np.arange(h) + 0.5) * (h0 / h)).astype(np.int64), h0 - 1)
    cols = np.minimum(np.floor((np.arange(w) + 0.5) * (w0 / w)).astype(np.int64), w0 - 1)
    return np.ascontiguousarray(depth[rows[:, None], cols[None, :]])


def read_gray(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Any image -> ``(H, W)`` uint8 grayscale; ``size = (H, W)`` resizes to that."""
    image = _imread(path, cv2.IMREAD_GRAYSCALE, "an image (PNG/JPEG)")
    return _resize(image, size)


def read_color(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Any image -> ``(H, W, 3)`` uint8 RGB; ``size = (H, W)`` resizes to that."""
    image = _imread(path, cv2.IMREAD_COLOR, "an image (PNG/JPEG)")
    return _resize(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), size)


def image_size(path: str | Path) -> tuple[int, int]:
    """``(H, W)`` of an image file (decodes it; raises InputError if unreadable)."""
    image = _imread(path, cv2.IMREAD_UNCHANGED, "an image (PNG/JPEG)")
    return int(image.shape[0]), int(image.shape[1])


def _read_matrix(path: str | Path, shape: tuple[int, int], what: str) -> np.ndarray:
    path = require_file(path, what)
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except (ValueError, UnicodeDecodeError):
        raise InputError(
            path, f"expected {what} (whitespace-separated numbers), found non-numeric text"
        ) from None
    if values.size != shape[0] * shape[1]:
        raise InputError(
            path, f"expected {what} ({shape[0]}x{shape[1]} numbers), found {values.size} numbers"
        )
    matrix = values.reshape(shape)
    if not np.isfinite(matrix).all():
        raise InputError(path, f"expected {what} with finite values, found inf/NaN")
    return matrix


def check_rigid(transform: np.ndarray, where: str | Path) -> np.ndarray:
    """Checks that ``transform`` is a finite ``(4, 4)`` rigid transform; returns it as float64.

    Rigid: ``|R^T R - I|_max <= 1e-3``, ``|det R - 1| <= 1e-3`` and last row ``[0, 0, 0, 1]``.
    """
    transform = np.asarray(transform, dtype=np.float64)
    if transform.shape != (4, 4):
        raise InputError(where, f"expected a 4x4 rigid transform, found shape {transform.shape}")
    if not np.isfinite(transform).all():
        raise InputError(where, "expected a 4x4 rigid transform with finite values, found inf/NaN")
    rot = transform[:3, :3]
    ortho = np.abs(rot.T @ rot - np.eye(3)).max()
    det = np.linalg.det(rot)
    bottom = np.abs(transform[3] - np.array([0.0, 0.0, 0.0, 1.0])).max()
    if ortho > RIGID_TOL or abs(det - 1.0) > RIGID_TOL or bottom > RIGID_TOL:
        raise InputError(
            where,
            f"expected a rigid 4x4 transform (rotation with R^T R = I, det 1, "
            f"last row 0 0 0 1), found |R^T R - I| = {ortho:.2g}, det = {det:.4g}",
        )
    return transform


def nearest_rigid(transform: np.ndarray) -> np.ndarray:
    """``(4, 4)`` float64 with its rotation block projected onto SO(3) (SVD, the nearest rotation in
    Frobenius norm), translation kept and last row ``0 0 0 1``. Real releases' poses deviate
    slightly (7-Scenes: ~3e-4), and composing two of them can leave SO(3) by more than the
    :func:`check_rigid` tolerance."""
    transform = np.asarray(transform, np.float64)
    u, _, vt = np.linalg.svd(transform[:3, :3])
    out = np.eye(4)
    out[:3, :3] = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    out[:3, 3] = transform[:3, 3]
    return out


def read_pose(path: str | Path) -> np.ndarray:
    """Text file with a 4x4 rigid transform (16 numbers, row-major) -> ``(4, 4)`` float64."""
    return check_rigid(_read_matrix(path, (4, 4), "a 4x4 pose"), path)


def read_intrinsics(path: str | Path, default: np.ndarray | None = None) -> np.ndarray:
    """Text file with a 3x3 intrinsics matrix -> ``(3, 3)`` float64.

    A missing file returns ``default`` (copied) when given, else raises InputError. The matrix
    must look like a pinhole K: fx, fy > 0, zero skew row ``[0, 0, 1]`` at the bottom.
    """
    path = Path(path)
    if not path.exists() and default is not None:
        return np.array(default, dtype=np.float64)
    k = _read_matrix(path, (3, 3), "a 3x3 intrinsics matrix")
    check_intrinsics(k, path)
    return k


def check_intrinsics(k: np.ndarray, where: str | Path) -> np.ndarray:
    """Checks a ``(3, 3)`` pinhole K: finite, fx > 0, fy > 0, bottom row ``[0, 0, 1]``."""
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (3, 3) or not np.isfinite(k).all():
        raise InputError(where, f"expected a finite 3x3 intrinsics matrix, found shape {k.shape}")
    if k[0, 0] <= 0 or k[1, 1] <= 0 or np.abs(k[2] - np.array([0.0, 0.0, 1.0])).max() > 1e-6:
        raise InputError(
            where, "expected pinhole intrinsics [[fx 0 cx] [0 fy cy] [0 0 1]] with fx, fy > 0"
        )
    return k
