"""What every raw RGB-D reader returns: sequences of posed frames, ready for `data prepare`; and the
split of such sequences by frame index (``--split-by-index``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mincd_bench.errors import InputError


@dataclass(frozen=True)
class Frame:
    """One posed RGB-D frame of a raw release.

    Attributes:
        frame_id: stable name of the frame inside its sequence (e.g. ``"000042"``).
        color_file: colour image (any size; resized to the depth size when they differ).
        depth_file: 16-bit depth PNG; ``depth / depth_scale`` is metres.
        camera_to_world: ``(4, 4)`` float64, metres.
        intrinsics: ``(3, 3)`` float64 intrinsics of the depth image (colour registered to it).
        depth_scale: raw units per metre (1000 for millimetres).
        depth_invalid: raw values that mean "no depth" (7-Scenes: 65535; others: 0).
        max_depth: depths beyond this (metres) are dropped.
        color_intrinsics: ``(3, 3)`` intrinsics of the colour image when it is *not* registered
            to the depth camera (ScanNet: separate colour and depth cameras); ``None`` (default)
            = colour already registered (same camera, a plain resize maps it to the depth size).
            When given, load the colour with ``scannet.register_color_to_depth``.
    """

    frame_id: str
    color_file: Path
    depth_file: Path
    camera_to_world: np.ndarray
    intrinsics: np.ndarray
    depth_scale: float = 1000.0
    depth_invalid: tuple[int, ...] = (0, 65535)
    max_depth: float = 6.0
    color_intrinsics: np.ndarray | None = None


@dataclass
class RawSequence:
    """An ordered run of frames of one scene.

    Attributes:
        dataset: dataset name written into every pair (``7scenes``, ``synthetic-7scenes``, ...).
        scene: scene name (``office``, ``scene_11``, ...).
        name: sequence name inside the scene (``seq-01``).
        split: ``train``, ``val`` or ``test``.
        frames: frames in capture order.
    """

    dataset: str
    scene: str
    name: str
    split: str
    frames: list[Frame] = field(default_factory=list)


def split_by_index(sequences: list[RawSequence], fraction: float) -> list[RawSequence]:
    """Each sequence -> first ``round(fraction * len)`` frames as ``train``, the rest as ``test``.

    Both parts keep the sequence's name, so a fragment (built per RawSequence) never straddles
    the cut. Any split the reader gave is overridden.
    """
    if not 0.0 < float(fraction) < 1.0:
        raise InputError("--split-by-index", f"expected a fraction in (0, 1), found {fraction}")
    out = []
    for seq in sequences:
        cut = int(round(float(fraction) * len(seq.frames)))
        for split, frames in (("train", seq.frames[:cut]), ("test", seq.frames[cut:])):
            if frames:
                out.append(
                    RawSequence(
                        dataset=seq.dataset,
                        scene=seq.scene,
                        name=seq.name,
                        split=split,
                        frames=list(frames),
                    )
                )
    return out
