"""Reader for the prepared pair layout (2D3D-MATR's release, and what ``data prepare`` writes).

Layout::

    ROOT/metadata/{train,val,test}.pkl      list of dicts, one per image/fragment pair
    ROOT/data/<scene>/camera-intrinsics.txt 3x3 K (fallback 585/585/320/240)
    ROOT/data/...                           image, depth PNG (mm) and cloud .npy (float32 (N, 3))

Required keys of each dict (2D3D-MATR): ``image_file``, ``depth_file``, ``cloud_file`` (paths
relative to ``ROOT/data``), ``cloud_to_image`` (4x4: cloud frame -> camera frame, our
``cloud_to_camera``), ``overlap``, ``scene_name``. Optional keys written by ``data prepare`` and
used when present: ``intrinsics`` (3x3), ``dataset``, ``pair_id``, ``frame_ids``, ``seq_name``, and
(format 2 and up, ``data prepare``'s ``PREPARED_FORMAT``) ``format_version``, ``cloud_color_file``
(uint8 (N, 3) RGB), ``cloud_normal_file`` (float32 (N, 3) unit normals, cloud frame),
``image_normal_file`` (a normal map, :mod:`mincd_bench.data.normals`). An entry without
``format_version`` is format 1 (points only). Without ``dataset`` the name comes from
``ROOT/summary.json`` (``data prepare``), else the folder name; without ``pair_id`` it is the cloud
file's path without suffix.
"""

from __future__ import annotations

import json
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mincd_bench.data.io import check_intrinsics, check_rigid, read_intrinsics, require_dir
from mincd_bench.data.summary import PrepareSummary
from mincd_bench.errors import InputError

SPLITS = ("train", "val", "test")
REQUIRED_KEYS = (
    "image_file",
    "depth_file",
    "cloud_file",
    "cloud_to_image",
    "overlap",
    "scene_name",
)
DEFAULT_INTRINSICS = np.array([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]])


@dataclass
class PairMeta:
    """One image/fragment pair of a prepared dataset.

    Attributes:
        image_file, depth_file, cloud_file: absolute paths (image any format; depth uint16 mm
            PNG with 0/65535 = no depth; cloud ``.npy`` float32 ``(N, 3)`` in the cloud frame, m).
        cloud_to_camera: ``(4, 4)`` float64, cloud frame -> camera frame of the image.
        intrinsics: ``(3, 3)`` float64, at the image/depth resolution.
        overlap: share of fragment points visible in the image (as prepared).
        scene, dataset, pair_id: names; ``pair_id`` is unique within the dataset.
        split: the metadata file it came from; seq_name, frame_ids: provenance when known.
        format_version: of the prepared entry (1: points only; 2: with the two files below; 3: the
            normals from up to 128 neighbours).
        cloud_color_file, cloud_normal_file: the cloud's per-point RGB and normals (format 2), else
            None.
        image_normal_file: a precomputed normal map of the image, else None.
    """

    image_file: Path
    depth_file: Path
    cloud_file: Path
    cloud_to_camera: np.ndarray
    intrinsics: np.ndarray
    overlap: float
    scene: str
    dataset: str
    pair_id: str
    split: str = ""
    seq_name: str = ""
    frame_ids: tuple[str, ...] = field(default_factory=tuple)
    format_version: int = 1
    cloud_color_file: Path | None = None
    cloud_normal_file: Path | None = None
    image_normal_file: Path | None = None


def require_point_attributes(pairs: list[PairMeta], root: str | Path, why: str) -> None:
    """InputError (one line: what to rerun) unless every pair has point colours and normals of the
    current prepared format (``PREPARED_FORMAT``: format 2's normals, from 16 neighbours, are
    estimated again by a rerun); ``why`` names what needs them (``model.inputs=paper``)."""
    from mincd_bench.data.prepare import PREPARED_FORMAT

    old = [
        p
        for p in pairs
        if p.cloud_color_file is None
        or p.cloud_normal_file is None
        or p.format_version < PREPARED_FORMAT
    ]
    if not old:
        return
    root = Path(root)
    summary = PrepareSummary.read(root)
    source = summary.provenance.source if summary is not None else "SRC"
    found = "points only" if old[0].format_version < 2 else "normals from 16 neighbours"
    does = (
        "it adds them in place"
        if old[0].format_version < 2
        else "it estimates the normals again in place"
    )
    raise InputError(
        root,
        f"expected prepared pairs with point colours and normals (prepared format "
        f"{PREPARED_FORMAT}) for {why}, found {len(old)} of {len(pairs)} pairs of format "
        f"{old[0].format_version} ({found}); rerun `mincd-bench data prepare {source} --out "
        f"{root}` ({does}) or use model.inputs=matr",
    )


def prepare_source(root: str | Path) -> str:
    """The raw folder a prepared (or half-prepared) folder came from: its summary's provenance,
    else the parameters ``data prepare`` writes before the first fragment, else ``SRC``."""
    root = Path(root)
    summary = PrepareSummary.read(root)
    if summary is not None:
        return summary.provenance.source
    try:
        source = json.loads((root / "prepare.json").read_text(encoding="utf-8")).get("source")
    except (OSError, ValueError, AttributeError):
        source = None
    return source if isinstance(source, str) else "SRC"


def unfinished(root: str | Path) -> str | None:
    """The one-line fault of a folder ``data prepare`` did not finish (its summary says incomplete,
    or it has the parameters but no metadata yet: killed early), naming the command that finishes
    it; None for a complete folder, a raw one, or a stand-in prepared in part by design."""
    root = Path(root)
    summary = PrepareSummary.read(root)
    if summary is not None and (summary.complete or summary.sequences_prepared is not None):
        return None
    if summary is None and (is_prepared(root) or not (root / "prepare.json").is_file()):
        return None
    found = (
        f"{sum(summary.pairs.values())} pairs so far" if summary is not None else "no metadata yet"
    )
    return (
        f"expected a completely prepared dataset, found one `data prepare` did not finish "
        f"({found}); rerun `mincd-bench data prepare {prepare_source(root)} --out {root}` with the "
        f"same options to finish"
    )


def require_complete(root: str | Path) -> None:
    """InputError when ``data prepare`` did not finish ``root`` (:func:`unfinished`)."""
    fault = unfinished(root)
    if fault is not None:
        raise InputError(root, fault)


def is_prepared(root: str | Path) -> bool:
    """True if ``root/metadata`` holds at least one of ``train/val/test.pkl``."""
    return any((Path(root) / "metadata" / f"{s}.pkl").is_file() for s in SPLITS)


def _metadata_file(root: Path, split: str) -> Path:
    if split not in SPLITS:
        raise InputError("split", f"expected one of {', '.join(SPLITS)}, found {split!r}")
    return root / "metadata" / f"{split}.pkl"


def _check_keys(entry, where: str) -> None:
    missing = [k for k in REQUIRED_KEYS if not isinstance(entry, dict) or k not in entry]
    if missing:
        raise InputError(
            where, f"expected a dict with keys {', '.join(REQUIRED_KEYS)}, missing {missing[0]}"
        )


def read_entries(root: str | Path, split: str, check_keys: bool = True) -> list[dict]:
    """The raw list of dicts of ``ROOT/metadata/<split>.pkl`` (keys checked unless
    ``check_keys=False``)."""
    root = Path(root)
    path = _metadata_file(root, split)
    if not path.is_file():
        present = [s for s in SPLITS if _metadata_file(root, s).is_file()]
        raise InputError(
            path,
            f"expected the {split} metadata of a prepared dataset "
            f"(present: {', '.join(present) or 'no metadata/*.pkl'})",
        )
    try:
        with open(path, "rb") as fh:
            entries = pickle.load(fh)
    except Exception as err:  # noqa: BLE001 - any unpickling failure is bad input
        raise InputError(
            path, f"expected a pickled list of pair dicts, could not read it ({type(err).__name__})"
        ) from None
    if not isinstance(entries, (list, tuple)):
        raise InputError(
            path, f"expected a pickled list of pair dicts, found {type(entries).__name__}"
        )
    if check_keys:
        for i, entry in enumerate(entries):
            _check_keys(entry, f"{path}[{i}]")
    return list(entries)


def _default_dataset(root: Path) -> str:
    summary = PrepareSummary.read(root)
    return summary.dataset if summary is not None else root.resolve().name


def available_scenes(root: str | Path) -> dict[str, list[str]]:
    """Split -> sorted scene names, for each ``metadata/<split>.pkl`` present."""
    root = require_dir(root, "a prepared dataset folder (metadata/*.pkl, data/)")
    return {
        s: sorted({str(e["scene_name"]) for e in read_entries(root, s)})
        for s in SPLITS
        if _metadata_file(root, s).is_file()
    }


class _Context:
    """Per-root lookups shared by the entries of one metadata file."""

    def __init__(self, root: Path):
        self.root = root
        self._k: dict[str, np.ndarray] = {}
        self._dataset: str | None = None

    def intrinsics(self, scene: str) -> np.ndarray:
        if scene not in self._k:
            self._k[scene] = read_intrinsics(
                self.root / "data" / scene / "camera-intrinsics.txt", default=DEFAULT_INTRINSICS
            )
        return self._k[scene]

    def dataset(self) -> str:
        if self._dataset is None:
            self._dataset = _default_dataset(self.root)
        return self._dataset


def entry_to_pair(ctx: _Context, split: str, index: int, e: dict) -> PairMeta:
    """One metadata dict -> PairMeta (checks ``cloud_to_image``, intrinsics and ``overlap``)."""
    where = f"{_metadata_file(ctx.root, split)}[{index}]"
    _check_keys(e, where)
    scene = str(e["scene_name"])
    if e.get("intrinsics") is not None:
        k = check_intrinsics(np.asarray(e["intrinsics"], dtype=np.float64), f"{where}.intrinsics")
    else:
        k = ctx.intrinsics(scene)
    try:
        overlap = float(e["overlap"])
    except (TypeError, ValueError):
        raise InputError(
            where, f"expected a number for 'overlap', found {e['overlap']!r}"
        ) from None
    try:
        transform = np.asarray(e["cloud_to_image"], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            f"{where}.cloud_to_image", "expected a 4x4 rigid transform (numbers)"
        ) from None
    data = ctx.root / "data"
    cloud_file = str(e["cloud_file"])
    optional = {
        k: (data / str(e[k]) if e.get(k) else None)
        for k in ("cloud_color_file", "cloud_normal_file", "image_normal_file")
    }
    return PairMeta(
        image_file=data / str(e["image_file"]),
        depth_file=data / str(e["depth_file"]),
        cloud_file=data / cloud_file,
        cloud_to_camera=check_rigid(transform, f"{where}.cloud_to_image"),
        intrinsics=k,
        overlap=overlap,
        scene=scene,
        dataset=str(e.get("dataset") or ctx.dataset()),
        pair_id=str(e.get("pair_id") or str(Path(cloud_file).with_suffix(""))),
        split=split,
        seq_name=str(e.get("seq_name", "")),
        frame_ids=tuple(str(f) for f in e.get("frame_ids", ())),
        format_version=int(e.get("format_version", 1)),
        **optional,
    )


def load_pairs(root: str | Path, split: str, scenes: list[str] | None = None) -> list[PairMeta]:
    """Pairs of one split, optionally only of ``scenes`` (in metadata order).

    Raises InputError for a missing split file, a missing key, a non-rigid ``cloud_to_image``,
    bad intrinsics, or a scene name not in this split (listing the ones that are).
    Files are not opened here (see ``data check``).
    """
    root = require_dir(root, "a prepared dataset folder (metadata/*.pkl, data/)")
    entries = list(enumerate(read_entries(root, split)))
    present = sorted({str(e["scene_name"]) for _, e in entries})
    if scenes is not None:
        unknown = [s for s in scenes if s not in present]
        if unknown:
            raise InputError(
                _metadata_file(root, split),
                f"expected scenes of the {split} split "
                f"({', '.join(present) or 'none'}), found unknown scene "
                f"{unknown[0]!r}",
            )
        wanted = set(scenes)
        entries = [(i, e) for i, e in entries if str(e["scene_name"]) in wanted]
    ctx = _Context(root)
    return [entry_to_pair(ctx, split, i, e) for i, e in entries]
