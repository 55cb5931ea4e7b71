"""A tiny exact test scene: a box room with a pillar, ray-cast in numpy, written in the 7-Scenes
layout.

Depth is exact (mm rounding only), so fused fragments and GT poses must agree to about a
millimetre; the texture is a function of the world position (consistent across views).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

ROOM = np.array([[-2.0, -1.2, -2.0], [2.0, 1.2, 2.5]])  # min, max corners (m)
PILLAR = np.array([[0.3, -1.2, 1.0], [0.7, 1.2, 1.4]])
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])
SIZE = (48, 64)  # H, W


def yaw_pose(yaw: float, position) -> np.ndarray:
    """camera_to_world: camera looking along +z rotated by ``yaw`` about the y axis, at
    ``position``."""
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    pose[:3, 3] = position
    return pose


def trajectory(n: int, phase: float = 0.0) -> list[np.ndarray]:
    """Smooth camera path: slow yaw sweep and sideways drift (a few cm per frame)."""
    return [
        yaw_pose(
            0.25 * np.sin(phase + 0.15 * i),
            [0.03 * i - 0.2, 0.01 * np.sin(0.3 * i), -0.5 + 0.01 * i],
        )
        for i in range(n)
    ]


def render(
    camera_to_world: np.ndarray, k: np.ndarray = K, size=SIZE
) -> tuple[np.ndarray, np.ndarray]:
    """-> (depth (H, W) metres, colour (H, W, 3) uint8 RGB) of the room seen from
    ``camera_to_world``."""
    h, w = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack(
        [(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1
    ).reshape(-1, 3)
    d = rays @ camera_to_world[:3, :3].T
    o = camera_to_world[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        far = np.where(d > 0, ROOM[1], ROOM[0])
        t = np.nanmin(
            np.where(d != 0, (far - o) / d, np.inf), axis=1
        )  # inside the room: nearest wall exit
        t0 = (PILLAR[0] - o) / d
        t1 = (PILLAR[1] - o) / d
        tmin = np.nanmax(np.minimum(t0, t1), axis=1)
        tmax = np.nanmin(np.maximum(t0, t1), axis=1)
    hit = (tmax >= tmin) & (tmin > 0)
    t = np.where(hit & (tmin < t), tmin, t)
    points = o + d * t[:, None]
    depth = t.reshape(h, w)  # ray z component in the camera is 1, so t is the depth
    checker = (np.floor(points * 4.0).astype(int).sum(1) % 2).reshape(h, w)
    shade = (0.5 + 0.5 * np.cos(points[:, 0] * 3.0 + points[:, 2] * 2.0)).reshape(h, w)
    color = np.stack([60 + 150 * checker, 40 + 180 * shade, 120 + 0 * shade], -1).astype(np.uint8)
    return depth, color


def write_sequence(
    seq_dir: Path, poses: list[np.ndarray], color_ext: str = "png", invalid: int = 65535
) -> None:
    """Writes ``frame-XXXXXX.{color.<ext>, depth.png, pose.txt}``; a few depth pixels marked
    invalid."""
    seq_dir.mkdir(parents=True, exist_ok=True)
    for i, pose in enumerate(poses):
        depth, color = render(pose)
        mm = np.round(depth * 1000).astype(np.uint16)
        mm[::7, ::11] = invalid
        stem = seq_dir / f"frame-{i:06d}"
        cv2.imwrite(f"{stem}.color.{color_ext}", cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
        cv2.imwrite(f"{stem}.depth.png", mm)
        np.savetxt(f"{stem}.pose.txt", pose)


def make_dataset(
    root: Path,
    scenes=("chess", "office"),
    seqs: int = 2,
    frames: int = 12,
    splits: bool = True,
    intrinsics: bool = True,
    name: str | None = None,
) -> Path:
    """A 7-Scenes-layout folder: ``scenes`` x ``seqs`` sequences of ``frames`` frames.

    With ``splits``, seq-01 is listed in TrainSplit.txt and seq-02 in TestSplit.txt.
    """
    for s, scene in enumerate(scenes):
        for q in range(1, seqs + 1):
            write_sequence(root / scene / f"seq-{q:02d}", trajectory(frames, phase=s + 0.7 * q))
        if intrinsics:
            np.savetxt(root / scene / "camera-intrinsics.txt", K)
        if splits:
            (root / scene / "TrainSplit.txt").write_text("sequence1\n")
            if seqs > 1:
                (root / scene / "TestSplit.txt").write_text(
                    "\n".join(f"sequence{q}" for q in range(2, seqs + 1)) + "\n"
                )
    if name is not None:
        (root / "dataset.json").write_text(json.dumps({"name": name, "synthetic": True}))
    return root
