"""The embedded synthetic stand-ins: how each is rendered and prepared (:class:`SyntheticDefault`),
by name, and where generated data live.

``synthetic`` is an alias of ``synthetic-7scenes``. Generated data live under ``$MINCD_DATA``
(default ``<repo>/data``): ``<name>`` holds the raw render, ``<name>-prepared`` the pairs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mincd_bench.config import ROOT

SYNTH_SEED = 0


@dataclass(frozen=True)
class SyntheticDefault:
    """How one embedded default is rendered (:func:`~mincd_bench.data.synthetic.synthesize`) and
    prepared (:class:`~mincd_bench.data.prepare.PrepareOptions`).

    Attributes:
        dataset: the renderer's layout (``7scenes``, ``rgbdv2-like``, ..., ``pretrain``).
        frames: frames per scene, over all its sequences.
        fragment_stride, val_every, voxel: the prepare options of the same names.
        sequences: per scene; None = the renderer's default (7scenes: min(3, frames), else 1).
        seed: the renderer's seed.
        overlap_threshold: pairs kept from this overlap; None = the render's manifest's.
        version: the default's version, when it grew (None: the first); in the spec, so run ids,
            records and prepared folders of one version are never taken for another's.
        extra: per scene ``(scene, extra train, extra test)`` sequences after the ``sequences``
            (:func:`~mincd_bench.data.synthetic.catalogue.grown_layout`); () = none.
    """

    dataset: str
    frames: int
    fragment_stride: int
    val_every: int
    voxel: float
    sequences: int | None = None
    seed: int = SYNTH_SEED
    overlap_threshold: float | None = None
    version: int | None = None
    extra: tuple[tuple[str, int, int], ...] = ()

    def layout(self) -> dict[str, tuple[list[int], list[int], list[int]]] | None:
        """Scene -> ``(frames per sequence, train, test)`` of the scenes that grew (None: none)."""
        if not self.extra:
            return None
        from mincd_bench.data.synthetic.catalogue import grown_layout

        return {
            scene: grown_layout(self.dataset, self.frames, self.sequences, n_train, n_test)
            for scene, n_train, n_test in self.extra
        }

    def spec(self) -> dict[str, Any]:
        """The spec recorded beside the prepared data and in run ids: every field that is set, and
        the renderer's version (a new renderer is a new experiment); the pretraining set's also its
        rooms per style (the catalogue's, which grew three times: 5 -> 15 -> 30 -> 60)."""
        from mincd_bench.data.synthetic import VERSION
        from mincd_bench.data.synthetic.catalogue import PRETRAIN, PRETRAIN_ROOMS

        fields = (
            "dataset",
            "frames",
            "sequences",
            "fragment_stride",
            "val_every",
            "seed",
            "voxel",
            "overlap_threshold",
            "version",
        )
        rooms = {"rooms": PRETRAIN_ROOMS} if self.dataset == PRETRAIN else {}
        extra = (
            {
                "extra_sequences": {
                    scene: {"train": n_train, "test": n_test}
                    for scene, n_train, n_test in self.extra
                }
            }
            if self.extra
            else {}
        )
        return {
            **{k: getattr(self, k) for k in fields if getattr(self, k) is not None},
            **rooms,
            **extra,
            "renderer_version": VERSION,
        }


# The embedded defaults (the same for every profile, so one render serves all).
# 7-Scenes stand-in: 5 sequences of 100 frames per scene (4 train, 1 test), each a stretch of its
# own random loop through the room, so the test stretch sees what some train stretch saw (with the
# former 3 x 50 frames, office's test cameras were 3.4-3.8 m from every train camera); fragments of
# 25 frames every 5 -> 16 per sequence; every 6th fragment of a train sequence is validation. Every
# default is prepared at 2 cm voxels: `data prepare`'s 1 cm default wrote 3.2 GB and took ~30 min
# here for clouds that the cpu profile cuts to 4096 points (the paper profile: 30 000 of the ~190k
# left at 2 cm). Version 2 grows every scene's test split and the train split of Table 1's training
# scenes (chess, office, kitchen; Table 2 trains on kitchen) by more sequences of 100 frames after
# those five, so that a paired comparison resolves (docs/comparison.md): at least 120 test pairs a
# scene and 300 train pairs a training scene, sized from the pairs the five sequences kept (office
# keeps about 11 of a test sequence's 16 fragments and 7.5 of a train sequence's 14, the other
# scenes nearly all). Sequences 1-5 render as in version 1 (their frames, split and pairs are
# version 1's).
SEVEN_SCENES_EXTRA = (
    ("chess", 19, 8),
    ("fire", 0, 8),
    ("heads", 0, 8),
    ("office", 38, 13),
    ("pumpkin", 0, 8),
    ("kitchen", 19, 8),
    ("stairs", 0, 8),
)  # (scene, more train, more test sequences)
SYNTHETIC = {
    "synthetic-7scenes": SyntheticDefault(
        "7scenes",
        frames=500,
        sequences=5,
        fragment_stride=5,
        val_every=6,
        voxel=0.02,
        version=2,
        extra=SEVEN_SCENES_EXTRA,
    ),
    "synthetic-rgbdv2-like": SyntheticDefault(
        "rgbdv2-like", frames=50, fragment_stride=5, val_every=0, voxel=0.02
    ),
    "synthetic-scannet-like": SyntheticDefault(
        "scannet-like", frames=50, fragment_stride=5, val_every=0, voxel=0.02
    ),
    "synthetic-realsense-like": SyntheticDefault(
        "realsense-like", frames=50, fragment_stride=5, val_every=0, voxel=0.02
    ),
    # The MATR trunk's pretraining set: PRETRAIN_ROOMS rooms of each of the 10 styles from another
    # seed and scene indices (data/synthetic/catalogue.py), 2 sequences of 60 frames per room; room
    # r4 of each style is validation (its test split). Prepared at 2 cm voxels (the cpu profile
    # keeps 4096 points of a fragment) and pairs kept from overlap 0.4 (7-Scenes: 0.5; at 0.5 only
    # ~45 % of these fragments are kept).
    "synthetic-pretrain": SyntheticDefault(
        "pretrain",
        frames=120,
        sequences=2,
        fragment_stride=5,
        val_every=0,
        seed=1,
        voxel=0.02,
        overlap_threshold=0.4,
    ),
}
ALIASES = {"synthetic": "synthetic-7scenes"}


def data_home() -> Path:
    return Path(os.environ.get("MINCD_DATA", ROOT / "data"))


def synthetic_spec(data: str) -> dict[str, Any] | None:
    """The render + prepare spec behind an embedded dataset name (``synthetic``, a stand-in), else
    None."""
    name = ALIASES.get(str(data), str(data))
    return SYNTHETIC[name].spec() if name in SYNTHETIC else None
