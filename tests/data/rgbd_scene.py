"""Analytic RGB-D renderer for reader fixtures: a wall and a tilted floor, textured by world
position.

Depth is exact ray/plane intersection, so a reader that gets poses or intrinsics wrong is caught
by comparing fused geometry, and colour is a smooth function of the world point, so colour
registration can be checked against a direct rendering.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

# planes n . X = d in world coordinates (metres): a wall ahead and a floor tilted towards the camera
PLANES = [
    (np.array([0.0, 0.0, 1.0]), 2.5),
    (np.array([0.0, 1.0, 0.35]) / np.linalg.norm([0.0, 1.0, 0.35]), 0.9),
]


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """XYZ Euler angles (rad) -> ``(3, 3)``."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return r_z @ r_y @ r_x


def trajectory(n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` camera_to_world ``(4, 4)`` poses drifting smoothly (a few cm and degrees per frame)."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        pose = np.eye(4)
        pose[:3, :3] = rotation(*(np.array([0.02, -0.03, 0.01]) * i + rng.normal(0, 0.005, 3)))
        pose[:3, 3] = np.array([0.03, 0.01, -0.02]) * i + rng.normal(0, 0.003, 3)
        poses.append(pose)
    return poses


def _rays(camera_to_world: np.ndarray, k: np.ndarray, size: tuple[int, int]):
    h, w = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays_c = np.stack(
        [(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1
    )  # z = 1
    rays_w = rays_c @ camera_to_world[:3, :3].T
    return camera_to_world[:3, 3], rays_w


def render_depth(camera_to_world: np.ndarray, k: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``(H, W)`` float64 metres (z in the camera) of the nearest plane in front of the camera, 0 =
    none."""
    origin, rays = _rays(camera_to_world, k, size)
    best = np.full(size, np.inf)
    for normal, d in PLANES:
        denom = rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (d - origin @ normal) / denom
        s[~(s > 0)] = np.inf
        best = np.minimum(best, s)
    best[~np.isfinite(best)] = 0.0
    return best


def render_color(camera_to_world: np.ndarray, k: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB: smooth sinusoids of the seen world point (black where nothing is
    hit)."""
    origin, rays = _rays(camera_to_world, k, size)
    depth = render_depth(camera_to_world, k, size)
    points = origin + rays * depth[..., None]
    rgb = np.stack(
        [
            np.sin(3.0 * points[..., 0]) + np.cos(2.0 * points[..., 2]),
            np.sin(2.5 * points[..., 1] + 1.0),
            np.cos(3.5 * points[..., 0] - 2.0 * points[..., 1]),
        ],
        -1,
    )
    out = np.clip(127.5 + 60.0 * rgb, 0, 255).astype(np.uint8)
    out[depth == 0] = 0
    return out


def write_depth(
    path: str | Path, depth_m: np.ndarray, scale: float = 1000.0, invalid: int = 0
) -> None:
    """Metres -> 16-bit PNG of ``round(depth * scale)``; 0 m -> ``invalid``."""
    raw = np.round(depth_m * scale).clip(0, 65535).astype(np.uint16)
    raw[depth_m <= 0] = invalid
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), raw)


def write_color(path: str | Path, rgb: np.ndarray) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def write_matrix(path: str | Path, matrix: np.ndarray) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, matrix, fmt="%.9f")


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """``(3, 3)`` -> unit quaternion ``(w, x, y, z)`` with w >= 0 (independent of the reader's
    formula)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def gt_alignment_residual(pair, cloud_to_camera: np.ndarray | None = None) -> float:
    """Median distance (m) from the GT-transformed fragment points that project into the image to
    their nearest back-projected depth pixel: a check of the prepared pair's geometry."""
    from scipy.spatial import cKDTree

    from mincd_bench.data.io import read_depth
    from mincd_bench.geometry.camera import apply_transform, depth_to_points, project

    transform = pair.cloud_to_camera if cloud_to_camera is None else cloud_to_camera
    depth = read_depth(pair.depth_file)
    points = apply_transform(np.load(pair.cloud_file).astype(np.float64), transform)
    pix, z = project(points, pair.intrinsics)
    h, w = depth.shape
    inside = (
        (z > 0)
        & (pix[:, 0] >= -0.5)
        & (pix[:, 0] < w - 0.5)
        & (pix[:, 1] >= -0.5)
        & (pix[:, 1] < h - 0.5)
    )
    img_points, _ = depth_to_points(depth, pair.intrinsics)
    dist, _ = cKDTree(img_points).query(points[inside], k=1)
    return float(np.median(dist))
