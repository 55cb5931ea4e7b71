"""What the synthetic datasets hold: their names, scenes, splits, sequence sizes and cameras.

Datasets: ``7scenes`` (the seven 7-Scenes styles, one room each), the stand-ins ``rgbdv2-like``,
``scannet-like``, ``realsense-like`` (scenes ``S1``..``S7`` of their style) and ``pretrain``.

Sequences: ``frames`` frames per scene are split over ``sequences`` sequences as evenly as
possible, earlier sequences taking the remainder (100 frames / 3 sequences = 34, 33, 33, so every
sequence holds a full 25-frame fragment). 7-Scenes styles: the last ``max(1, n // 3)`` sequences
are the test split (3 sequences: sequence1-2 train, sequence3 test); stand-ins are test-only.
"""

from __future__ import annotations

import json
import re

import numpy as np

from mincd_bench.data.synthetic.styles import SEVEN_SCENES, STAND_INS, STYLES
from mincd_bench.errors import InputError

GENERATOR = "mincd-bench synthetic renderer (mincd_bench.data.synthetic)"
VERSION = "1.0"  # bump whenever the same seed would render different pixels
IMAGE_SIZE = (480, 640)  # (H, W) of the 7-Scenes release
DATASETS = ("7scenes",) + STAND_INS
STAND_IN_SCENES = tuple(f"S{k}" for k in range(1, 8))
# The pretraining set (`--dataset pretrain`): PRETRAIN_ROOMS rooms of every style (the seven
# 7-Scenes styles and the three stand-ins), scene "<style>-rK". Its rooms are built with scene
# indices from PRETRAIN_INDEX_BASE on (evaluation rooms use 0, stand-ins 0..6) and, through the
# registry, another seed, so no pretraining room is an evaluation room. Room r4 of each style
# (PRETRAIN_VALIDATION_ROOM) is the validation split (written as that room's test split): the trunk
# is validated on rooms it never saw. The set had 5 rooms a style (r0-r4) until the trunk's step
# 24000, 15 (r5-r14 added) until its step 46800, 30 (r15-r29 added) until its step 61600, 60
# (r30-r59 added) until its step 109200, 75 (r60-r74 added) until its step 114800, and 90 (r75-r89
# added) from there (docs/trunk.md). A room's seed and scene index do not depend on the room count,
# so earlier rooms render as before, the held-out set stays, and a prepared set that grows keeps
# what it has prepared (data/render_plan.py). `pretrain.rooms` (A-B) trains on a block of the rooms
# only, and only that block and the held-out rooms are rendered: a 2-core session on a fresh machine
# renders a block it can afford (300 rooms ~1.5 h, estimated) instead of the whole set.
PRETRAIN = "pretrain"
PRETRAIN_STYLES = SEVEN_SCENES + STAND_INS
PRETRAIN_ROOMS = 90
PRETRAIN_VALIDATION_ROOM = 4
PRETRAIN_INDEX_BASE = 100
PRETRAIN_SCENES = tuple(f"{style}-r{k}" for style in PRETRAIN_STYLES for k in range(PRETRAIN_ROOMS))
SYNTH_DATASETS = DATASETS + (PRETRAIN,)  # what `data synth --dataset` accepts; `all` = DATASETS


def dataset_name(dataset: str) -> str:
    """Name written into ``dataset.json`` and every prepared pair (``synthetic-7scenes``, ...)."""
    return f"synthetic-{dataset}"


def scene_names(dataset: str) -> tuple[str, ...]:
    """Scene names of ``dataset``: the seven 7-Scenes styles, or ``S1``..``S7`` for a stand-in."""
    if dataset == "7scenes":
        return SEVEN_SCENES
    if dataset in STAND_INS:
        return STAND_IN_SCENES
    if dataset == PRETRAIN:
        return PRETRAIN_SCENES
    raise InputError(
        "--dataset", f"expected one of {', '.join(SYNTH_DATASETS + ('all',))}, found {dataset!r}"
    )


def scene_style(dataset: str, scene: str) -> tuple[str, int]:
    """``(style, scene_index)`` of a scene of a dataset."""
    if dataset == "7scenes":
        return scene, 0
    if dataset == PRETRAIN:
        style, room = scene.rsplit("-r", 1)
        return style, PRETRAIN_INDEX_BASE + int(room)
    return dataset, STAND_IN_SCENES.index(scene)


def intrinsics(dataset: str, scene: str, image_size=IMAGE_SIZE) -> np.ndarray:
    """``(3, 3)`` K of the scene at ``image_size = (H, W)`` (pixel-centre scaling from 480x640)."""
    s = STYLES[scene_style(dataset, scene)[0]].sensor
    k = np.array([[s.fx, 0, s.cx], [0, s.fy, s.cy], [0, 0, 1]], np.float64)
    if tuple(image_size) != IMAGE_SIZE:
        from mincd_bench.geometry.camera import scale_intrinsics

        k = scale_intrinsics(k, image_size[1] / IMAGE_SIZE[1], image_size[0] / IMAGE_SIZE[0])
    return k


def sequence_sizes(frames: int, sequences: int) -> list[int]:
    """Frames per sequence: as even as possible, earlier sequences take the remainder."""
    return [frames // sequences + (1 if k < frames % sequences else 0) for k in range(sequences)]


def is_pretrain_validation(scene: str) -> bool:
    """The pretraining set's held-out rooms: room r4 of each style."""
    return scene.endswith(f"-r{PRETRAIN_VALIDATION_ROOM}")


def pretrain_room(scene: str) -> int:
    """The room number K of the pretraining scene ``<style>-rK``."""
    return int(scene.rsplit("-r", 1)[1])


def pretrain_rooms(value) -> range:
    """The rooms ``pretrain.rooms`` selects: null = every room, ``"A-B"`` = rooms A to B (both
    included), a whole number = that room."""
    if value is None:
        return range(PRETRAIN_ROOMS)
    match = re.fullmatch(
        r"(\d+)(?:-(\d+))?", str(value).strip()
    )  # str(True) = "True" does not match
    if match:
        first, last = int(match[1]), int(match[2] if match[2] is not None else match[1])
        if first <= last < PRETRAIN_ROOMS:
            return range(first, last + 1)
    raise InputError(
        "pretrain.rooms",
        f"expected null or a room range A-B with 0 <= A <= B <= "
        f"{PRETRAIN_ROOMS - 1} (e.g. 30-44), found {json.dumps(value)}",
    )


def pretrain_train_scenes(rooms: range) -> tuple[str, ...]:
    """The training scenes of the rooms ``rooms`` of every style (the held-out room left out)."""
    return tuple(
        s for s in PRETRAIN_SCENES if pretrain_room(s) in rooms and not is_pretrain_validation(s)
    )


def pretrain_validation_scenes() -> tuple[str, ...]:
    """The held-out rooms' scenes (room r4 of every style), whatever block trains."""
    return tuple(s for s in PRETRAIN_SCENES if is_pretrain_validation(s))


def grown_layout(
    dataset: str, frames: int, sequences: int, extra_train: int = 0, extra_test: int = 0
) -> tuple[list[int], list[int], list[int]]:
    """``(frames per sequence, train, test)`` of a scene whose ``sequences`` sequences (``frames``
    frames over them, split by :func:`splits`) are followed by ``extra_test`` more test sequences
    and then ``extra_train`` more train sequences, each as long as the first.

    Sequence k renders the same frames whatever the count (its camera loop and noise are keyed by
    k), so the first ``sequences`` keep their frames and their split and a grown set holds the
    one it grew from: 7-Scenes' 5-sequence layout (1-4 train, 5 test) with 8 more test and 20 more
    train is 1-4 and 14-33 train, 5-13 test.
    """
    if frames % sequences:
        raise ValueError(
            f"grown_layout: expected frames divisible by sequences, found {frames} / {sequences}"
        )
    train, test = splits(dataset, sequences)
    n = sequences
    test = test + list(range(n + 1, n + extra_test + 1))
    train = train + list(range(n + extra_test + 1, n + extra_test + extra_train + 1))
    return [frames // sequences] * (n + extra_test + extra_train), train, test


def splits(dataset: str, sequences: int, scene: str | None = None) -> tuple[list[int], list[int]]:
    """``(train, test)`` 1-based sequence numbers (pretraining set: of ``scene``)."""
    if dataset == PRETRAIN:
        every = list(range(1, sequences + 1))
        return ([], every) if is_pretrain_validation(scene or "") else (every, [])
    if dataset != "7scenes":
        return [], list(range(1, sequences + 1))
    n_test = max(1, sequences // 3)
    return list(range(1, sequences - n_test + 1)), list(
        range(sequences - n_test + 1, sequences + 1)
    )
