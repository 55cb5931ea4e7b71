"""Reader for the RGB-D Scenes Dataset v2 release (Lai et al., University of Washington).

Release layout (the two archives ``rgbd-scenes-v2_imgs.zip`` and ``rgbd-scenes-v2_pc.zip`` unpack
into one ``rgbd-scenes-v2/`` folder; ``root`` may be that folder or its parent)::

    root/imgs/scene_NN/XXXXX-color.png   640x480 RGB, registered to the depth camera
    root/imgs/scene_NN/XXXXX-depth.png   640x480 uint16 millimetres, 0 = no depth
    root/pc/NN.pose                      one line per frame, in frame order: a b c d x y z
    root/pc/NN.ply                       the fused scene cloud (not read: fragments are re-fused)

Pose convention (chosen, with sources): each line of ``NN.pose`` is the unit quaternion
``a + bi + cj + dk`` (scalar first, ``w x y z``) followed by the translation ``x y z`` in metres,
and the pose maps camera coordinates into the frame of the scene cloud ``pc/NN.ply``, i.e. it is
``camera_to_world``. Sources: the dataset page describes each scene as a point cloud "created by
aligning a set of video frames", one pose per frame; the public RGB-D Scenes v2 -> TUM converter
(github.com/XiaoHan-Git/RGBD_Scenes_To_TUM, ``main.cpp``) reads each line as ``qw qx qy qz x y z``
and writes it unchanged as TUM ground truth (camera pose in the world); a TUM/Washington
loop-closure script (``read_file_washington``) likewise takes columns 0-3 as the rotation and 4-6
as the position. ``quaternion="xyzw"`` switches the order should a redistribution differ;
``data prepare``'s GT-alignment residual exposes a wrong convention immediately (fused frames
stop agreeing).

Camera: Kinect v1 at 640x480, fx = fy = 570.3, cx = 320, cy = 240 (the release's stated values,
also used by the TUM converter above). Splits follow 2D3D-MATR: scenes 1-8 train, 9-10 val,
11-14 test (``split="matr"``); ``split="all-test"`` puts every scene in test (cross-dataset use).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mincd_bench.data.frames import Frame, RawSequence
from mincd_bench.data.io import check_rigid, image_size, read_depth, require_dir, require_file
from mincd_bench.errors import InputError

FORMAT = "rgbdv2"
DATASET = "rgbdv2"
default_overlap = 0.3  # 2D3D-MATR's pair threshold for RGB-D Scenes V2 (DESIGN 4)

INTRINSICS = np.array([[570.3, 0.0, 320.0], [0.0, 570.3, 240.0], [0.0, 0.0, 1.0]])
IMAGE_SIZE = (480, 640)  # (H, W) of colour and depth
DEPTH_SCALE = 1000.0  # millimetres
DEPTH_INVALID = (0,)
MATR_SPLIT = {
    **{n: "train" for n in range(1, 9)},
    9: "val",
    10: "val",
    **{n: "test" for n in range(11, 15)},
}
SPLITS = ("matr", "all-test")
QUAT_UNIT_TOL = 1e-3  # | |q| - 1 | above this -> not a unit quaternion

_SCENE_RE = re.compile(r"^scene_(\d+)$")
_COLOR_RE = re.compile(r"^(\d+)-color\.png$")


def _release_root(root: Path) -> Path:
    """``root`` itself, or ``root/rgbd-scenes-v2`` when the parent of the release was given."""
    root = Path(root)
    if not (root / "imgs").is_dir() and (root / "rgbd-scenes-v2" / "imgs").is_dir():
        return root / "rgbd-scenes-v2"
    return root


def detect(root: str | Path) -> bool:
    """True if ``root`` (or ``root/rgbd-scenes-v2``) has ``imgs/scene_NN/`` folders and
    ``pc/*.pose``."""
    root = _release_root(Path(root))
    imgs, pc = root / "imgs", root / "pc"
    if not imgs.is_dir() or not pc.is_dir():
        return False
    has_scene = any(_SCENE_RE.match(p.name) and p.is_dir() for p in imgs.iterdir())
    return has_scene and any(pc.glob("*.pose"))


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) ``(..., 4)`` as ``(w, x, y, z)`` -> rotation matrices ``(..., 3, 3)``."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def read_pose_file(path: str | Path, quaternion: str = "wxyz") -> np.ndarray:
    """``pc/NN.pose`` -> ``(N, 4, 4)`` float64 camera_to_world, one per non-empty line.

    Args:
        quaternion: order of the four rotation numbers on each line: ``"wxyz"`` (the release,
            default) or ``"xyzw"``.
    """
    if quaternion not in ("wxyz", "xyzw"):
        raise InputError("quaternion", f"expected 'wxyz' or 'xyzw', found {quaternion!r}")
    path = require_file(
        path, "an RGB-D Scenes V2 pose file (one 'qw qx qy qz x y z' line per frame)"
    )
    poses = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}:{lineno}"
        try:
            values = np.array(line.split(), dtype=np.float64)
        except ValueError:
            raise InputError(
                where, "expected 7 numbers 'qw qx qy qz x y z', found non-numeric text"
            ) from None
        if values.size != 7:
            raise InputError(where, f"expected 7 numbers 'qw qx qy qz x y z', found {values.size}")
        if not np.isfinite(values).all():
            raise InputError(where, "expected 7 finite numbers 'qw qx qy qz x y z', found inf/NaN")
        quat = values[:4] if quaternion == "wxyz" else values[[3, 0, 1, 2]]
        norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > QUAT_UNIT_TOL:
            raise InputError(
                where, f"expected a unit quaternion in the first 4 numbers, found norm {norm:.4g}"
            )
        pose = np.eye(4)
        pose[:3, :3] = quaternion_to_rotation(quat)
        pose[:3, 3] = values[4:]
        poses.append(check_rigid(pose, where))
    if not poses:
        raise InputError(
            path, "expected one 'qw qx qy qz x y z' line per frame, found an empty file"
        )
    return np.stack(poses)


def _scene_number(name: str | int, root: Path) -> int:
    """``"scene_07"``, ``"07"``, ``"7"`` or ``7`` -> 7."""
    text = str(name)
    match = _SCENE_RE.match(text)
    if match:
        return int(match.group(1))
    if text.isdigit():
        return int(text)
    raise InputError(root / "imgs" / text, "expected a scene name like 'scene_01' (or its number)")


def _read_scene(root: Path, number: int, split: str, quaternion: str) -> RawSequence:
    scene = f"scene_{number:02d}"
    img_dir = root / "imgs" / scene
    color_files = sorted(
        (p for p in img_dir.iterdir() if _COLOR_RE.match(p.name)),
        key=lambda p: int(_COLOR_RE.match(p.name).group(1)),
    )
    if not color_files:
        raise InputError(img_dir, "expected XXXXX-color.png / XXXXX-depth.png frames, found none")
    pose_file = root / "pc" / f"{number:02d}.pose"
    poses = read_pose_file(pose_file, quaternion)
    if len(poses) != len(color_files):
        raise InputError(
            pose_file,
            f"expected one pose line per frame of {img_dir} "
            f"({len(color_files)} frames), found {len(poses)} lines",
        )
    frames = []
    for index, (color_file, pose) in enumerate(zip(color_files, poses, strict=False)):
        stem = _COLOR_RE.match(color_file.name).group(1)
        if int(stem) != index:
            raise InputError(
                color_file,
                f"expected frames numbered 00000, 00001, ... without gaps "
                f"(frame {index} pairs with pose line {index + 1}), found {stem}",
            )
        depth_file = require_file(
            img_dir / f"{stem}-depth.png", f"the depth PNG of {color_file.name}"
        )
        frames.append(
            Frame(
                frame_id=stem,
                color_file=color_file,
                depth_file=depth_file,
                camera_to_world=pose,
                intrinsics=INTRINSICS.copy(),
                depth_scale=DEPTH_SCALE,
                depth_invalid=DEPTH_INVALID,
            )
        )
    for file, what in ((frames[0].depth_file, "depth"), (frames[0].color_file, "colour")):
        size = (
            read_depth(file).shape if what == "depth" else image_size(file)
        )  # depth: also checks 16-bit
        if size != IMAGE_SIZE:
            raise InputError(
                file,
                f"expected a {IMAGE_SIZE[1]}x{IMAGE_SIZE[0]} {what} image (the intrinsics "
                f"fx=fy=570.3, cx=320, cy=240 are for that size), found {size[1]}x{size[0]}",
            )
    return RawSequence(dataset=DATASET, scene=scene, name=scene, split=split, frames=frames)


def read_rgbdv2(
    root: str | Path,
    split: str = "matr",
    scenes: list[str | int] | None = None,
    quaternion: str = "wxyz",
) -> list[RawSequence]:
    """RGB-D Scenes V2 release -> one RawSequence per scene (``scene_NN``; its one sequence has the
    same name).

    Args:
        root: the ``rgbd-scenes-v2`` folder (with ``imgs/`` and ``pc/``) or its parent.
        split: ``"matr"`` (2D3D-MATR: 1-8 train, 9-10 val, 11-14 test) or ``"all-test"``.
        scenes: subset to read (``"scene_11"``, ``"11"`` or ``11``); default every
            ``imgs/scene_NN``.
        quaternion: order of the rotation numbers in ``NN.pose``: ``"wxyz"`` (release) or
            ``"xyzw"``.

    Every frame: colour ``XXXXX-color.png``, depth ``XXXXX-depth.png`` (mm, 0 invalid), pose from
    line ``XXXXX + 1`` of ``pc/NN.pose``, intrinsics :data:`INTRINSICS`.
    """
    if split not in SPLITS:
        raise InputError(
            "split", f"expected one of {', '.join(SPLITS)} for RGB-D Scenes V2, found {split!r}"
        )
    root = _release_root(Path(root))
    imgs = require_dir(
        root / "imgs", "the RGB-D Scenes V2 image folder imgs/ (with scene_NN/ inside)"
    )
    require_dir(root / "pc", "the RGB-D Scenes V2 pose folder pc/ (with NN.pose files)")
    present = sorted(
        int(_SCENE_RE.match(p.name).group(1))
        for p in imgs.iterdir()
        if p.is_dir() and _SCENE_RE.match(p.name)
    )
    if not present:
        raise InputError(imgs, "expected scene_NN/ folders, found none")
    if scenes is None:
        wanted = present
    else:
        wanted = [_scene_number(s, root) for s in scenes]
        missing = [n for n in wanted if n not in present]
        if missing:
            names = ", ".join(f"scene_{n:02d}" for n in present)
            raise InputError(
                imgs / f"scene_{missing[0]:02d}", f"expected one of the scenes present ({names})"
            )
    sequences = []
    for number in wanted:
        if split == "matr":
            if number not in MATR_SPLIT:
                raise InputError(
                    imgs / f"scene_{number:02d}",
                    "expected scene_01..scene_14 for split 'matr' "
                    "(use split='all-test' for other scenes)",
                )
            scene_split = MATR_SPLIT[number]
        else:
            scene_split = "test"
        sequences.append(_read_scene(root, number, scene_split, quaternion))
    return sequences
