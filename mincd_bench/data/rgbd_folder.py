"""Reader for a plain RGB-D folder: the minimal layout for data from your own sensor.

Layout (full description with examples: ``docs/self-collected-layout.md``)::

    ROOT/intrinsics.txt          K of the depth image: 3x3 (9 numbers) or one line "fx fy cx cy"
    ROOT/intrinsics_color.txt    optional: K of the colour image when colour is NOT registered
                                 to the depth camera (then it is registered at load time)
    ROOT/config.yaml             optional: depth_scale (raw units per metre, default 1000 = mm),
                                 max_depth (m, default 6), depth_invalid (default [0]),
                                 dataset (name written into every pair), split (default test)
    ROOT/color/NAME.png|jpg      colour frames
    ROOT/depth/NAME.png          16-bit depth, same NAME (file stem) as its colour frame
    ROOT/poses/NAME.txt          optional: 4x4 camera_to_world (row-major, metres)

``ROOT`` is one scene when it has ``color/``; otherwise every sub-folder with ``color/`` is a
scene (its own ``intrinsics*.txt`` / ``config.yaml`` override ROOT's). Frames are ordered by
natural sort of NAME (``2`` before ``10``).

With ``poses/``, a scene is one RawSequence and ``data prepare`` fuses fragments of consecutive
frames as for any release. Without ``poses/``, every frame is its own one-frame RawSequence
(named after the frame, identity pose): its fragment is that frame's own depth, so the pair
tests registration of an image against its own depth cloud, and no frames are ever fused with
made-up poses whatever fragment size is asked for.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

from mincd_bench.data.frames import Frame, RawSequence
from mincd_bench.data.io import (
    check_intrinsics,
    image_size,
    read_depth,
    read_pose,
    require_dir,
    require_file,
)
from mincd_bench.errors import InputError

FORMAT = "rgbd-folder"
DEFAULT_DATASET = "self-collected"
COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")
SPLITS = ("train", "val", "test")
DEFAULTS = {
    "depth_scale": 1000.0,
    "max_depth": 6.0,
    "depth_invalid": (0,),
    "dataset": DEFAULT_DATASET,
    "split": "test",
}
LAYOUT_DOC = "docs/self-collected-layout.md"


def _natural_key(name: str):
    return [
        (0, int(part), "") if part.isdigit() else (1, 0, part)
        for part in re.split(r"(\d+)", name)
        if part
    ]


def _scene_dirs(root: Path) -> list[Path]:
    if (root / "color").is_dir():
        return [root]
    return sorted(
        (p for p in root.iterdir() if p.is_dir() and (p / "color").is_dir()),
        key=lambda p: _natural_key(p.name),
    )


def detect(root: str | Path) -> bool:
    """True if ``root`` (or a sub-folder) has ``color/`` + ``depth/`` and an ``intrinsics.txt``
    applies."""
    root = Path(root)
    if not root.is_dir():
        return False
    for scene_dir in _scene_dirs(root):
        if (scene_dir / "depth").is_dir() and (
            (scene_dir / "intrinsics.txt").is_file() or (root / "intrinsics.txt").is_file()
        ):
            return True
    return False


def read_intrinsics_file(path: str | Path) -> np.ndarray:
    """``intrinsics.txt``: 9 numbers (3x3 K, row-major) or 4 numbers ``fx fy cx cy`` -> ``(3, 3)``
    float64."""
    path = require_file(
        path, "intrinsics (3x3 matrix, or one line 'fx fy cx cy'); see " + LAYOUT_DOC
    )
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except (ValueError, UnicodeDecodeError):
        raise InputError(
            path,
            "expected intrinsics as numbers (3x3 matrix or 'fx fy cx cy'), found non-numeric text",
        ) from None
    if values.size == 9:
        k = values.reshape(3, 3)
    elif values.size == 4:
        fx, fy, cx, cy = values
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    else:
        raise InputError(
            path, f"expected 9 numbers (3x3 K) or 4 numbers 'fx fy cx cy', found {values.size}"
        )
    return check_intrinsics(k, path)


def _read_config(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise InputError(
            path, f"expected a YAML mapping, found invalid YAML ({str(err).splitlines()[0]})"
        ) from None
    if config is None:
        return {}
    if not isinstance(config, dict):
        raise InputError(
            path, f"expected a YAML mapping of {', '.join(DEFAULTS)}, found {type(config).__name__}"
        )
    unknown = sorted(set(config) - set(DEFAULTS))
    if unknown:
        raise InputError(
            path, f"expected only the keys {', '.join(DEFAULTS)}, found {unknown[0]!r}"
        )
    return {key: (path, value) for key, value in config.items()}


def _checked(settings: dict) -> dict:
    """``{key: (where, value)}`` -> validated ``{key: value}``."""
    out = {}
    for key, (where, value) in settings.items():
        if key in ("depth_scale", "max_depth"):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InputError(where, f"expected {key} a positive number, found {value!r}")
            value = float(value)
        elif key == "depth_invalid":
            items = value if isinstance(value, (list, tuple)) else [value]
            if not all(
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 65535 for v in items
            ):
                raise InputError(
                    where, f"expected depth_invalid a list of raw values 0..65535, found {value!r}"
                )
            value = tuple(items)
        elif key == "split":
            if value not in SPLITS:
                raise InputError(
                    where, f"expected split one of {', '.join(SPLITS)}, found {value!r}"
                )
        elif key == "dataset" and (not isinstance(value, str) or not value.strip()):
            raise InputError(where, f"expected dataset a non-empty name, found {value!r}")
        out[key] = value
    return out


def _frame_files(scene_dir: Path) -> list[tuple[str, Path, Path]]:
    color_dir = scene_dir / "color"
    depth_dir = require_dir(
        scene_dir / "depth",
        "the depth folder depth/ (16-bit PNGs named like color/); see " + LAYOUT_DOC,
    )
    colors = {}
    for path in color_dir.iterdir():
        if path.is_file() and path.suffix.lower() in COLOR_SUFFIXES:
            if path.stem in colors:
                raise InputError(
                    path, f"expected one colour file per name, found also {colors[path.stem].name}"
                )
            colors[path.stem] = path
    if not colors:
        raise InputError(color_dir, "expected colour frames NAME.png or NAME.jpg, found none")
    out = []
    for stem in sorted(colors, key=_natural_key):
        depth_file = require_file(
            depth_dir / f"{stem}.png",
            f"the 16-bit depth PNG of {colors[stem].name} (same name as the colour frame)",
        )
        out.append((stem, colors[stem], depth_file))
    return out


def _read_scene(root: Path, scene_dir: Path, options: dict) -> list[RawSequence]:
    k_file = scene_dir / "intrinsics.txt"
    k_depth = read_intrinsics_file(k_file if k_file.is_file() else root / "intrinsics.txt")
    kc_file = scene_dir / "intrinsics_color.txt"
    kc_file = kc_file if kc_file.is_file() else root / "intrinsics_color.txt"
    k_color = read_intrinsics_file(kc_file) if kc_file.is_file() else None

    settings = {key: ("default", value) for key, value in DEFAULTS.items()}
    settings.update(_read_config(root / "config.yaml"))
    if scene_dir != root:
        settings.update(_read_config(scene_dir / "config.yaml"))
    settings.update({key: (key, value) for key, value in options.items() if value is not None})
    cfg = _checked(settings)

    files = _frame_files(scene_dir)
    stem0, color0, depth0 = files[0]
    depth_hw = read_depth(depth0, scale=cfg["depth_scale"]).shape  # also checks it is 16-bit
    color_hw = image_size(color0)
    if k_color is None and depth_hw != color_hw:
        raise InputError(
            color0,
            f"expected colour registered to depth at the same size "
            f"{depth_hw[1]}x{depth_hw[0]} as {depth0.name}, found {color_hw[1]}x{color_hw[0]} "
            f"(give intrinsics_color.txt to register an unaligned colour camera)",
        )
    if not (0 < k_depth[0, 2] < depth_hw[1] and 0 < k_depth[1, 2] < depth_hw[0]):
        raise InputError(
            k_file if k_file.is_file() else root / "intrinsics.txt",
            f"expected intrinsics of the {depth_hw[1]}x{depth_hw[0]} depth image "
            f"(principal point inside it), found cx={k_depth[0, 2]:.1f}, cy={k_depth[1, 2]:.1f}",
        )

    pose_dir = scene_dir / "poses"
    posed = pose_dir.is_dir()
    frames = []
    for stem, color_file, depth_file in files:
        if posed:
            pose = read_pose(
                require_file(
                    pose_dir / f"{stem}.txt",
                    f"the 4x4 camera-to-world pose of {color_file.name} (poses/ exists)",
                )
            )
        else:
            pose = np.eye(4)
        frames.append(
            Frame(
                frame_id=stem,
                color_file=color_file,
                depth_file=depth_file,
                camera_to_world=pose,
                intrinsics=k_depth.copy(),
                depth_scale=cfg["depth_scale"],
                depth_invalid=cfg["depth_invalid"],
                max_depth=cfg["max_depth"],
                color_intrinsics=None if k_color is None else k_color.copy(),
            )
        )
    scene = scene_dir.name
    if posed:
        return [
            RawSequence(
                dataset=cfg["dataset"], scene=scene, name=scene, split=cfg["split"], frames=frames
            )
        ]
    return [
        RawSequence(
            dataset=cfg["dataset"],
            scene=scene,
            name=frame.frame_id,
            split=cfg["split"],
            frames=[frame],
        )
        for frame in frames
    ]


def read_rgbd_folder(
    root: str | Path,
    depth_scale: float | None = None,
    max_depth: float | None = None,
    depth_invalid: tuple[int, ...] | None = None,
    dataset: str | None = None,
    split: str | None = None,
    scenes: list[str] | None = None,
) -> list[RawSequence]:
    """Plain RGB-D folder -> RawSequences (one per scene with poses; one per frame without).

    Args:
        root: the folder (see the module docstring / ``docs/self-collected-layout.md``).
        depth_scale, max_depth, depth_invalid, dataset, split: override ``config.yaml``
            (defaults: 1000 raw units per metre, 6 m, ``(0,)``, ``"self-collected"``, ``"test"``).
        scenes: scene (sub-folder) names to read; default all.
    """
    root = require_dir(root, "an RGB-D folder (color/, depth/, intrinsics.txt); see " + LAYOUT_DOC)
    scene_dirs = _scene_dirs(root)
    if not scene_dirs:
        raise InputError(
            root,
            "expected color/ and depth/ in it, or scene sub-folders that have them; "
            "see " + LAYOUT_DOC,
        )
    if scenes is not None:
        by_name = {p.name: p for p in scene_dirs}
        missing = [s for s in scenes if s not in by_name]
        if missing:
            raise InputError(
                root / str(missing[0]), f"expected one of the scenes present ({', '.join(by_name)})"
            )
        scene_dirs = [by_name[s] for s in scenes]
    options = {
        "depth_scale": depth_scale,
        "max_depth": max_depth,
        "depth_invalid": depth_invalid,
        "dataset": dataset,
        "split": split,
    }
    sequences = []
    for scene_dir in scene_dirs:
        sequences.extend(_read_scene(root, scene_dir, options))
    return sequences
