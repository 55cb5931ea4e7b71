"""Reader for ScanNet scenes exported with the official SensReader (``reader.py --export_*``).

Layout (``root`` holds ``scene*/`` folders, or is one scene folder itself)::

    sceneXXXX_XX/color/N.jpg                     1296x968 colour (its own camera)
    sceneXXXX_XX/depth/N.png                     640x480 uint16 millimetres, 0 = no depth
    sceneXXXX_XX/pose/N.txt                      4x4 camera_to_world (depth camera), metres;
                                                 ``-inf``/``nan`` where tracking failed
    sceneXXXX_XX/intrinsic/intrinsic_depth.txt   4x4, top-left 3x3 = K of the depth image
    sceneXXXX_XX/intrinsic/intrinsic_color.txt   4x4, top-left 3x3 = K of the colour image

Frames are sorted by the number ``N``. Each Frame carries the depth intrinsics and, in
``color_intrinsics``, the colour intrinsics: the colour image is a different camera with another
field of view, so it must be *registered* to the depth image (:func:`register_color_to_depth`),
not just resized. Frames whose pose is not finite are skipped; the count is reported once per
scene as an :class:`InvalidPoseWarning` (printed once per scene by
Python's warnings; ``warnings.catch_warnings(record=True)`` collects the counts). A finite pose that
is not rigid is bad input (InputError). All scenes go to ``split="test"`` by default (the paper
tests on ScanNet only); ``split_file`` (one scene name per line, e.g. ScanNet's
``scannetv2_test.txt``) or ``scenes`` restricts the scenes read.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import cv2
import numpy as np

from mincd_bench.data.frames import Frame, RawSequence
from mincd_bench.data.io import (
    check_intrinsics,
    check_rigid,
    image_size,
    read_depth,
    require_dir,
    require_file,
)
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import scale_intrinsics

FORMAT = "scannet"
DATASET = "scannet"
DEPTH_SCALE = 1000.0  # millimetres
DEPTH_INVALID = (0,)
COLOR_SUFFIXES = (".jpg", ".jpeg", ".png")
SPLITS = ("train", "val", "test")

_NUMBER_RE = re.compile(r"^\d+$")


class InvalidPoseWarning(UserWarning):
    """Frames of a scene were skipped because their pose is not finite (ScanNet writes ``-inf``).

    Attributes: ``scene`` (name), ``skipped`` (frames skipped), ``total`` (frames in the export).
    """

    def __init__(self, scene: str, skipped: int, total: int):
        self.scene, self.skipped, self.total = scene, skipped, total
        super().__init__(
            f"{scene}: skipped {skipped} of {total} frames with an invalid (inf/NaN) pose"
        )


def _is_scene_dir(path: Path) -> bool:
    return path.is_dir() and (path / "color").is_dir() and (path / "pose").is_dir()


def detect(root: str | Path) -> bool:
    """True if ``root`` is an exported scene (``color/``, ``depth/``, ``pose/``, ``intrinsic/``) or
    holds ``scene*`` ones."""
    root = Path(root)
    if not root.is_dir():
        return False
    candidates = [root] + sorted(p for p in root.glob("scene*") if p.is_dir())
    return any(
        _is_scene_dir(p) and (p / "depth").is_dir() and (p / "intrinsic").is_dir()
        for p in candidates
    )


def _numbers(path: Path, count: int, what: str) -> np.ndarray:
    """Whitespace-separated numbers of a text file (``inf``/``nan`` allowed); exactly ``count`` of
    them."""
    path = require_file(path, what)
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except (ValueError, UnicodeDecodeError):
        raise InputError(
            path, f"expected {what} ({count} whitespace-separated numbers), found non-numeric text"
        ) from None
    if values.size != count:
        raise InputError(path, f"expected {what} ({count} numbers), found {values.size} numbers")
    return values


def read_intrinsic_4x4(path: str | Path) -> np.ndarray:
    """SensReader ``intrinsic_*.txt`` (4x4) -> its top-left ``(3, 3)`` pinhole K, float64."""
    path = Path(path)
    matrix = _numbers(path, 16, "a 4x4 intrinsics matrix (SensReader intrinsic_*.txt)").reshape(
        4, 4
    )
    if not np.isfinite(matrix).all():
        raise InputError(path, "expected a 4x4 intrinsics matrix with finite values, found inf/NaN")
    return check_intrinsics(matrix[:3, :3].copy(), path)


def read_scannet_pose(path: str | Path) -> np.ndarray | None:
    """``pose/N.txt`` -> ``(4, 4)`` float64 camera_to_world, or ``None`` when it is not finite (skip
    the frame)."""
    path = Path(path)
    pose = _numbers(path, 16, "a 4x4 camera-to-world pose").reshape(4, 4)
    if not np.isfinite(pose).all():
        return None
    return check_rigid(pose, path)


def register_color_to_depth(
    color: np.ndarray, k_color: np.ndarray, k_depth: np.ndarray, depth_size: tuple[int, int]
) -> np.ndarray:
    """Resamples a colour image onto the depth image's pixel grid.

    Both cameras are pinhole without distortion and share their optical centre and axes (as in
    ScanNet's exports, whose colour-to-depth extrinsic is taken as identity), so depth pixel
    ``(u_d, v_d)`` sees what colour pixel ``u_c = fx_c / fx_d * (u_d - cx_d) + cx_c`` (same for
    ``v``) sees: a 2D affine map. The image is first area-downsampled close to the depth scale
    (anti-aliasing), then warped bilinearly. Depth pixels outside the colour view become 0.

    Args:
        color: ``(Hc, Wc)`` or ``(Hc, Wc, C)`` image of the colour camera (any dtype OpenCV warps).
        k_color: ``(3, 3)`` intrinsics of ``color``; ``k_depth``: ``(3, 3)`` of the depth image.
        depth_size: ``(H, W)`` of the depth image.

    Returns:
        ``(H, W)`` or ``(H, W, C)``, same dtype as ``color``, pixel-aligned with the depth image.
    """
    height, width = int(depth_size[0]), int(depth_size[1])
    k_color = np.asarray(k_color, dtype=np.float64)
    k_depth = np.asarray(k_depth, dtype=np.float64)
    sx = k_depth[0, 0] / k_color[0, 0]
    sy = k_depth[1, 1] / k_color[1, 1]
    if (
        sx < 1.0 or sy < 1.0
    ):  # shrink first with area averaging, then only a small residual warp remains
        new_w = max(1, int(round(color.shape[1] * min(sx, 1.0))))
        new_h = max(1, int(round(color.shape[0] * min(sy, 1.0))))
        k_color = scale_intrinsics(k_color, new_w / color.shape[1], new_h / color.shape[0])
        color = cv2.resize(color, (new_w, new_h), interpolation=cv2.INTER_AREA)
    ax = k_color[0, 0] / k_depth[0, 0]
    ay = k_color[1, 1] / k_depth[1, 1]
    depth_to_color = np.array(
        [
            [ax, 0.0, k_color[0, 2] - ax * k_depth[0, 2]],
            [0.0, ay, k_color[1, 2] - ay * k_depth[1, 2]],
        ]
    )
    return cv2.warpAffine(
        color,
        depth_to_color,
        (width, height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def _color_file(color_dir: Path, number: str) -> Path | None:
    for suffix in COLOR_SUFFIXES:
        path = color_dir / f"{number}{suffix}"
        if path.is_file():
            return path
    return None


def _check_principal_point(k: np.ndarray, image_file: Path, k_file: Path, depth: bool) -> None:
    h, w = (
        read_depth(image_file).shape if depth else image_size(image_file)
    )  # depth: also checks 16-bit
    if not (0 < k[0, 2] < w and 0 < k[1, 2] < h):
        raise InputError(
            k_file,
            f"expected intrinsics of the {w}x{h} image {image_file.name} "
            f"(principal point inside it), found cx={k[0, 2]:.1f}, cy={k[1, 2]:.1f}",
        )


def _read_scene(scene_dir: Path, split: str, max_depth: float) -> RawSequence | None:
    scene = scene_dir.name
    color_dir = require_dir(
        scene_dir / "color", "the colour folder color/ of an exported ScanNet scene"
    )
    depth_dir = require_dir(
        scene_dir / "depth", "the depth folder depth/ of an exported ScanNet scene"
    )
    pose_dir = require_dir(scene_dir / "pose", "the pose folder pose/ of an exported ScanNet scene")
    k_depth_file = scene_dir / "intrinsic" / "intrinsic_depth.txt"
    k_color_file = scene_dir / "intrinsic" / "intrinsic_color.txt"
    k_depth = read_intrinsic_4x4(k_depth_file)
    k_color = read_intrinsic_4x4(k_color_file)

    numbers = sorted(
        {
            p.stem
            for p in color_dir.iterdir()
            if p.suffix.lower() in COLOR_SUFFIXES and _NUMBER_RE.match(p.stem)
        },
        key=int,
    )
    if not numbers:
        raise InputError(color_dir, "expected colour frames N.jpg (N = 0, 1, ...), found none")
    frames, skipped = [], 0
    for number in numbers:
        color_file = _color_file(color_dir, number)
        depth_file = require_file(
            depth_dir / f"{number}.png", f"the depth PNG of {color_file.name}"
        )
        pose = read_scannet_pose(pose_dir / f"{number}.txt")
        if pose is None:
            skipped += 1
            continue
        frames.append(
            Frame(
                frame_id=number,
                color_file=color_file,
                depth_file=depth_file,
                camera_to_world=pose,
                intrinsics=k_depth.copy(),
                depth_scale=DEPTH_SCALE,
                depth_invalid=DEPTH_INVALID,
                max_depth=max_depth,
                color_intrinsics=k_color.copy(),
            )
        )
    if skipped:
        warning = InvalidPoseWarning(scene, skipped, len(numbers))
        warnings.warn(warning, stacklevel=3)
    if not frames:
        return None
    _check_principal_point(k_depth, frames[0].depth_file, k_depth_file, depth=True)
    _check_principal_point(k_color, frames[0].color_file, k_color_file, depth=False)
    return RawSequence(dataset=DATASET, scene=scene, name=scene, split=split, frames=frames)


def _read_split_file(path: Path) -> list[str]:
    path = require_file(path, "a ScanNet split file (one scene name per line)")
    names = [
        line.strip()
        for line in path.read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    if not names:
        raise InputError(path, "expected one scene name per line (e.g. scene0707_00), found none")
    return names


def read_scannet(
    root: str | Path,
    split: str = "test",
    scenes: list[str] | None = None,
    split_file: str | Path | None = None,
    max_depth: float = 6.0,
) -> list[RawSequence]:
    """Exported ScanNet scenes -> one RawSequence per scene (name = scene name), frames in ``N``
    order.

    Args:
        root: folder of ``scene*`` exports, or one exported scene folder.
        split: split label given to every scene read (default ``"test"``: cross-dataset testing).
        scenes: names of the scenes to read; default every ``scene*`` folder.
        split_file: text file listing the scenes to read (one per line); combined with ``scenes``
            it keeps the names in both.
        max_depth: metres; deeper depth is dropped (DESIGN: 6 m).

    Scenes whose every pose is invalid are left out (with their warning).
    """
    if split not in SPLITS:
        raise InputError("split", f"expected one of {', '.join(SPLITS)}, found {split!r}")
    root = require_dir(
        root, "a folder of exported ScanNet scenes (scene*/color, depth, pose, intrinsic)"
    )
    if _is_scene_dir(root):
        available = {root.name: root}
    else:
        available = {p.name: p for p in sorted(root.glob("scene*")) if p.is_dir()}
        if not available:
            raise InputError(
                root,
                "expected exported ScanNet scene folders scene*/ (color/, depth/, pose/, "
                "intrinsic/), found none",
            )
    wanted = list(available) if scenes is None else [str(s) for s in scenes]
    if split_file is not None:
        listed = _read_split_file(Path(split_file))
        wanted = [s for s in listed if s in wanted] if scenes is not None else listed
        where = Path(split_file)
    else:
        where = root
    missing = [s for s in wanted if s not in available]
    if missing:
        raise InputError(
            where,
            f"expected scenes present under {root}, found unknown scene {missing[0]!r} "
            f"(present: {', '.join(sorted(available)) or 'none'})",
        )
    sequences = []
    for name in wanted:
        sequence = _read_scene(available[name], split, max_depth)
        if sequence is not None:
            sequences.append(sequence)
    return sequences
