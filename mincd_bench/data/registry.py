"""Dataset names -> prepared folders; the synthetic stand-ins are rendered and prepared on first use.

``synthetic`` is an alias of ``synthetic-7scenes``. Generated data live under ``$MINCD_DATA``
(default ``<repo>/data``): ``<name>`` holds the raw render, ``<name>-prepared`` the pairs.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mincd_bench.config import ROOT
from mincd_bench.data.prepared import is_prepared
from mincd_bench.errors import InputError

# How the embedded defaults are rendered and prepared (the same for every profile, so one render serves all).
# 7-Scenes stand-in: 5 sequences of 100 frames per scene (4 train, 1 test), each a stretch of its own
# random loop through the room, so the test stretch sees what some train stretch saw (with the former
# 3 x 50 frames, office's test cameras were 3.4-3.8 m from every train camera); fragments of 25 frames
# every 5 -> 16 per sequence; every 6th fragment of a train sequence is validation. Every default is
# prepared at 2 cm voxels: `data prepare`'s 1 cm default wrote 3.2 GB and took ~30 min here for clouds
# that the cpu profile cuts to 4096 points (the paper profile: 30 000 of the ~190k left at 2 cm).
SYNTHETIC = {
    "synthetic-7scenes": {"dataset": "7scenes", "frames": 500, "sequences": 5, "fragment_stride": 5, "val_every": 6, "voxel": 0.02},
    "synthetic-rgbdv2-like": {"dataset": "rgbdv2-like", "frames": 50, "fragment_stride": 5, "val_every": 0, "voxel": 0.02},
    "synthetic-scannet-like": {"dataset": "scannet-like", "frames": 50, "fragment_stride": 5, "val_every": 0, "voxel": 0.02},
    "synthetic-realsense-like": {"dataset": "realsense-like", "frames": 50, "fragment_stride": 5, "val_every": 0, "voxel": 0.02},
    # The MATR trunk's pretraining set: 5 rooms of each of the 10 styles from another seed and scene
    # indices (data/synthetic.py), 2 sequences of 60 frames per room; the last room of each style is
    # validation (its test split). Prepared at 2 cm voxels (the cpu profile keeps 4096 points of a
    # fragment) and pairs kept from overlap 0.4 (7-Scenes: 0.5; at 0.5 only ~45 % of these fragments are kept).
    "synthetic-pretrain": {"dataset": "pretrain", "frames": 120, "sequences": 2, "fragment_stride": 5,
                           "val_every": 0, "seed": 1, "voxel": 0.02, "overlap_threshold": 0.4},
}
ALIASES = {"synthetic": "synthetic-7scenes"}
SYNTH_SEED = 0


def data_home() -> Path:
    return Path(os.environ.get("MINCD_DATA", ROOT / "data"))


@dataclass
class ResolvedData:
    """A prepared dataset folder and where it came from."""

    name: str
    root: Path
    synthetic: bool
    provenance: dict[str, Any] = field(default_factory=dict)


def _summary(root: Path) -> dict[str, Any]:
    path = root / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else {}


SPEC_FILE = "synthetic-spec.json"


def synthetic_spec(data: str) -> dict[str, Any] | None:
    """The render + prepare spec behind an embedded dataset name (``synthetic``, a stand-in), else None."""
    from mincd_bench.data.synthetic import VERSION

    name = ALIASES.get(str(data), str(data))
    if name not in SYNTHETIC:
        return None
    return {**SYNTHETIC[name], "seed": SYNTHETIC[name].get("seed", SYNTH_SEED), "renderer_version": VERSION}


def ensure_synthetic(name: str, progress: bool = True) -> Path:
    """Renders and prepares a synthetic stand-in unless it is already there; returns the prepared root.

    The prepared folder records the spec it was built from (``synthetic-spec.json``); when the spec
    changes (a release that renders more frames, say), the render is extended (frames already on
    disk are kept) and the pairs are prepared afresh; an interrupted render or prepare resumes.
    """
    import shutil

    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.synthetic import synthesize

    spec = SYNTHETIC[name]
    record = synthetic_spec(name)
    raw, prepared = data_home() / name, data_home() / f"{name}-prepared"
    spec_path = prepared / SPEC_FILE
    current = json.loads(spec_path.read_text()) if spec_path.is_file() else None
    if current == record and is_prepared(prepared) and _summary(prepared).get("complete"):
        return prepared
    if prepared.exists() and current != record:
        shutil.rmtree(prepared)  # pairs of another spec (or of a release before spec files)
    synthesize(raw, dataset=spec["dataset"], frames=spec["frames"], sequences=spec.get("sequences"),
               seed=record["seed"], progress=progress)  # resumable: frames already written are skipped
    prepared.mkdir(parents=True, exist_ok=True)
    spec_path.write_text(json.dumps(record, indent=2))  # before preparing: an interrupted prepare resumes
    opts = PrepareOptions(fragment_stride=spec["fragment_stride"], val_every=spec["val_every"],
                          voxel=spec.get("voxel", PrepareOptions.voxel), overlap_threshold=spec.get("overlap_threshold"))
    prepare_dataset(raw, prepared, opts, progress=progress)
    return prepared


def resolve_data(data: str | Path, create: bool = True, progress: bool = True) -> ResolvedData:
    """``synthetic`` / a stand-in name / a prepared folder -> :class:`ResolvedData`."""
    text = str(data)
    name = ALIASES.get(text, text)
    if name in SYNTHETIC:
        root = ensure_synthetic(name, progress) if create else data_home() / f"{name}-prepared"
        return ResolvedData(name, root, True, _summary(root))
    root = Path(text).expanduser()
    if not root.exists():
        names = ", ".join(["synthetic", *SYNTHETIC])
        raise InputError(text, f"expected a prepared dataset folder or one of: {names}")
    if not is_prepared(root):
        raise InputError(root, "expected a prepared dataset (metadata/*.pkl); for a raw release run "
                               f"`mincd-bench data prepare {root} --out {root}-prepared` first")
    summary = _summary(root)
    return ResolvedData(summary.get("dataset", root.name), root.resolve(), bool(summary.get("synthetic", False)), summary)
