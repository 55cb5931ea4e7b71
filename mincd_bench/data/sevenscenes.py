"""Reader for the raw 7-Scenes layout (also what ``data synth`` writes).

Layout (``ROOT`` holds one folder per scene, or is itself one scene folder)::

    ROOT/dataset.json                     optional: {"name" or "dataset": ..., "synthetic": true}
                                          (data synth)
    ROOT/<scene>/camera-intrinsics.txt    optional 3x3 K; else ROOT/camera-intrinsics.txt;
                                          else 585/585/320/240
    ROOT/<scene>/TrainSplit.txt           optional, lines "sequence1", ... (-> seq-01)
    ROOT/<scene>/TestSplit.txt            optional
    ROOT/<scene>/seq-XX/frame-XXXXXX.color.png | .color.jpg
    ROOT/<scene>/seq-XX/frame-XXXXXX.depth.png   uint16 mm; 65535 (release) or 0 = no depth
    ROOT/<scene>/seq-XX/frame-XXXXXX.pose.txt    4x4 camera-to-world, metres

Splits: with split files, a sequence is train/test as listed there and unlisted sequences are
skipped; without them every sequence is ``train``. ``split_by_index=F`` overrides both: the first
``F`` of each sequence's frames are train, the rest test (two RawSequences with the same name,
so no fragment straddles the cut).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from mincd_bench.data.frames import Frame, RawSequence
from mincd_bench.data.frames import split_by_index as split_frames_by_index
from mincd_bench.data.io import read_intrinsics, read_pose, require_dir
from mincd_bench.errors import InputError

NAME = "7scenes"
SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")
DEFAULT_INTRINSICS = np.array([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]])
DEPTH_INVALID = (0, 65535)
MAX_DEPTH = 6.0

_SEQ = re.compile(r"^seq-(\d+)$")
_FRAME = re.compile(r"^frame-(\d+)\.(color\.png|color\.jpg|depth\.png|pose\.txt)$")
_SPLIT_LINE = re.compile(r"^sequence(\d+)$")
_LAYOUT = "<scene>/seq-XX/frame-XXXXXX.{color.png|color.jpg, depth.png, pose.txt}"


def _seq_dirs(folder: Path) -> list[Path]:
    try:
        return sorted(p for p in folder.iterdir() if p.is_dir() and _SEQ.match(p.name))
    except OSError:
        return []


def scene_dirs(root: str | Path) -> list[Path]:
    """Scene folders of a 7-Scenes root (folders holding ``seq-XX``); ``[root]`` if root is one
    scene."""
    root = Path(root)
    if _seq_dirs(root):
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and _seq_dirs(p)) if root.is_dir() else []


def detect(root: str | Path) -> bool:
    """True if ``root`` (or a scene folder in it) has ``seq-XX`` folders with
    ``frame-*.pose.txt``."""
    for scene in scene_dirs(root):
        for seq in _seq_dirs(scene):
            with os.scandir(seq) as it:
                if any(e.name.startswith("frame-") and e.name.endswith(".pose.txt") for e in it):
                    return True
    return False


def dataset_info(root: str | Path) -> dict:
    """``ROOT/dataset.json`` as a dict (``{}`` when absent); an unreadable file is an InputError."""
    path = Path(root) / "dataset.json"
    if not path.is_file():
        return {}
    try:
        info = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(
            path, f'expected a JSON object like {{"name": ..., "synthetic": ...}}: {err}'
        ) from None
    if not isinstance(info, dict):
        raise InputError(path, 'expected a JSON object like {"name": ..., "synthetic": ...}')
    return info


def _read_split_file(path: Path) -> list[str]:
    names = []
    for line in path.read_text().split():
        match = _SPLIT_LINE.match(line.strip())
        if not match:
            raise InputError(path, f"expected lines like 'sequence1', found {line.strip()!r}")
        names.append(f"seq-{int(match.group(1)):02d}")
    return names


def _splits(scene: Path, problems: list | None, wanted=None) -> dict[str, str] | None:
    """seq name -> split from the scene's split files, ``None`` when there are none; a listed
    sequence outside ``wanted`` (a set of ``scene/seq-XX``; None = all) need not exist."""
    files = {"train": scene / "TrainSplit.txt", "test": scene / "TestSplit.txt"}
    if not any(f.is_file() for f in files.values()):
        return None
    out: dict[str, str] = {}
    for split, path in files.items():
        if path.is_file():
            for name in _read_split_file(path):
                if wanted is not None and f"{scene.name}/{name}" not in wanted:
                    continue
                if not (scene / name).is_dir():
                    _fail(
                        InputError(
                            scene / name,
                            f"expected the sequence folder listed in {path.name}, found nothing",
                        ),
                        problems,
                    )
                    continue
                out[name] = split
    return out


def _fail(err: InputError, problems: list | None) -> None:
    if problems is None:
        raise err
    problems.append(err)


def read_sequence(
    seq_dir: Path,
    dataset: str,
    scene: str,
    split: str,
    intrinsics: np.ndarray,
    problems: list | None = None,
) -> RawSequence:
    """Frames of one ``seq-XX`` folder, in frame-number order; poses are read and checked."""
    files: dict[tuple[int, str], dict[str, str]] = {}
    with os.scandir(seq_dir) as it:
        for entry in it:
            match = _FRAME.match(entry.name)
            if match:
                key = (int(match.group(1)), match.group(1))
                files.setdefault(key, {})[match.group(2)] = entry.name
    if not files:
        raise InputError(
            seq_dir,
            "expected frames frame-XXXXXX.{color.png|color.jpg, depth.png, pose.txt}, found none",
        )
    sequence = RawSequence(dataset=dataset, scene=scene, name=seq_dir.name, split=split)
    for key in sorted(files):
        kinds = files[key]
        frame_id = key[1]
        stem = seq_dir / f"frame-{frame_id}"
        color = kinds.get("color.png") or kinds.get("color.jpg")
        missing = [
            (k, w)
            for k, w in (("depth.png", "a depth PNG"), ("pose.txt", "a 4x4 pose"))
            if k not in kinds
        ]
        if color is None:
            missing.insert(0, ("color.png", "a colour image (.color.png or .color.jpg)"))
        if missing:
            kind, what = missing[0]
            _fail(
                InputError(
                    f"{stem}.{kind}", f"expected {what} for frame {frame_id}, found nothing"
                ),
                problems,
            )
            continue
        try:
            pose = read_pose(seq_dir / kinds["pose.txt"])
        except InputError as err:
            _fail(err, problems)
            continue
        sequence.frames.append(
            Frame(
                frame_id=frame_id,
                color_file=seq_dir / color,
                depth_file=seq_dir / kinds["depth.png"],
                camera_to_world=pose,
                intrinsics=intrinsics,
                depth_scale=1000.0,
                depth_invalid=DEPTH_INVALID,
                max_depth=MAX_DEPTH,
            )
        )
    return sequence


def read_7scenes(
    root: str | Path,
    split_by_index: float | None = None,
    scenes: list[str] | None = None,
    problems: list | None = None,
    sequences: list[str] | None = None,
) -> list[RawSequence]:
    """All sequences of a raw 7-Scenes(-layout) folder.

    Args:
        root: dataset root (scene folders inside) or one scene folder.
        split_by_index: fraction F: first F of each sequence's frames train, rest test (overrides
            split files). ``None``: split files, else everything train.
        scenes: read only these scene folders (unknown -> InputError listing the present ones).
        problems: when a list, per-frame problems (missing file, bad pose) are appended and the
            frame skipped instead of raising (``data check --all``).
        sequences: read only these ``scene/seq-XX`` (the embedded synthetic default, rendered
            sequence by sequence as runs need them); None = all.
    Returns:
        sequences in (scene, sequence) order; dataset name from ``ROOT/dataset.json`` (``name``,
        else ``dataset``), else ``7scenes``.
    """
    root = require_dir(root, "a 7-Scenes dataset folder")
    wanted = None if sequences is None else set(sequences)
    present = scene_dirs(root)
    if not present:
        raise InputError(root, f"expected a 7-Scenes folder ({_LAYOUT}), found no seq-XX folders")
    if scenes is not None:
        by_name = {p.name: p for p in present}
        unknown = [s for s in scenes if s not in by_name]
        if unknown:
            raise InputError(
                root / unknown[0], f"expected one of the scenes present ({', '.join(by_name)})"
            )
        present = [by_name[s] for s in scenes]
    info = dataset_info(root)
    dataset = str(info.get("name") or info.get("dataset") or NAME)
    root_k = read_intrinsics(root / "camera-intrinsics.txt", default=DEFAULT_INTRINSICS)
    sequences = []
    for scene in present:
        k = read_intrinsics(scene / "camera-intrinsics.txt", default=root_k)
        splits = _splits(scene, problems, wanted)
        for seq_dir in _seq_dirs(scene):
            if wanted is not None and f"{scene.name}/{seq_dir.name}" not in wanted:
                continue
            split = "train" if splits is None else splits.get(seq_dir.name)
            if split is None:
                continue
            try:
                sequences.append(read_sequence(seq_dir, dataset, scene.name, split, k, problems))
            except InputError as err:
                _fail(err, problems)
    if split_by_index is not None:
        sequences = split_frames_by_index(sequences, split_by_index)
    return sequences
