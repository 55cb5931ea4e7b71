"""``data check``: validates a raw or prepared dataset folder, file by file.

Prepared (``metadata/*.pkl``): every entry's keys, files present and readable, image and depth of
the same size, cloud ``(N, 3)`` finite and non-empty, ``cloud_to_image`` rigid, intrinsics sane
(fx, fy > 0, principal point inside the image), the image's normal map (if any) of its size, unit
length and facing the camera, overlap in [0, 1]; plus the GT-alignment
residual of a sample of pairs (:func:`alignment_residual`).
Raw (any registered format): the reader's own checks (layout, poses rigid), then per frame the
colour and depth readable, of the same size (unless the colour is a separate camera), intrinsics
sane for the depth size, a normal map beside the colour frame likewise (:func:`check_frame`, which
``data prepare`` applies too), and per sequence
some valid depth.

The first problem raises InputError; ``collect=True`` lists every problem instead.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from mincd_bench.data import prepared
from mincd_bench.data.frames import Frame
from mincd_bench.data.io import (
    check_intrinsics,
    check_rigid,
    image_size,
    read_depth,
    require_dir,
    require_file,
)
from mincd_bench.data.readers import resolve_format
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, depth_to_points, project


def alignment_residual(
    points: np.ndarray, cloud_to_camera: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray
) -> float:
    """Median 3D distance (m) from GT-transformed fragment points to their back-projected pixel
    neighbours.

    Points are moved into the camera with ``cloud_to_camera``; those with z > 0 that project
    (nearest pixel) inside the image onto a valid depth pixel are matched to the nearest
    back-projected depth pixel (``cKDTree``). NaN when no point qualifies.
    """
    cam = apply_transform(points, cloud_to_camera)
    pixels, z = project(cam, intrinsics)
    u, v = np.round(pixels[:, 0]), np.round(pixels[:, 1])
    h, w = depth.shape
    inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    idx = np.flatnonzero(inside)
    idx = idx[depth[v[idx].astype(np.int64), u[idx].astype(np.int64)] > 0]
    if idx.size == 0:
        return float("nan")
    image_points, _ = depth_to_points(depth, intrinsics)
    dist, _ = cKDTree(image_points).query(cam[idx], k=1)
    return float(np.median(dist))


@dataclass
class CheckReport:
    """What ``data check`` found. ``counts``: kind-specific numbers; ``problems``: one line each."""

    root: Path
    kind: str  # "prepared" or "raw"
    format: str
    counts: dict[str, Any] = field(default_factory=dict)
    residuals: list[float] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


class _Problems:
    def __init__(self, collect: bool, report: CheckReport):
        self.collect, self.report = collect, report

    def add(self, err: InputError) -> None:
        if not self.collect:
            raise err
        self.report.problems.append(str(err))


def _check_intrinsics_for(k: np.ndarray, size: tuple[int, int], where) -> None:
    check_intrinsics(k, where)
    h, w = size
    if not (0 <= k[0, 2] <= w and 0 <= k[1, 2] <= h):
        raise InputError(
            where,
            f"expected the principal point inside the {w}x{h} image, found "
            f"cx = {k[0, 2]:.4g}, cy = {k[1, 2]:.4g}",
        )


def check_normal_map_file(path: Path, size: tuple[int, int], intrinsics: np.ndarray) -> None:
    """InputError unless the image normal map ``path`` (:mod:`mincd_bench.data.normals`) reads as a
    16-bit map of the image's ``size`` (H, W), unit length where set and facing the camera."""
    from mincd_bench.data.normals import check_normal_map, read_normal_map

    check_normal_map(read_normal_map(path), size, intrinsics, path)


def _check_pair(pair: prepared.PairMeta) -> tuple[np.ndarray, np.ndarray]:
    require_file(pair.image_file, "the pair's image")
    require_file(pair.depth_file, "the pair's depth PNG")
    require_file(pair.cloud_file, "the pair's .npy cloud")
    size = image_size(pair.image_file)
    depth = read_depth(pair.depth_file)
    if depth.shape != size:
        raise InputError(
            pair.image_file,
            f"expected the size of its depth {pair.depth_file.name} "
            f"({depth.shape[1]}x{depth.shape[0]}), found {size[1]}x{size[0]}",
        )
    try:
        cloud = np.load(pair.cloud_file, allow_pickle=False)
    except Exception as err:  # noqa: BLE001 - any unreadable array is bad input
        raise InputError(
            pair.cloud_file,
            f"expected a .npy float array (N, 3), could not read it ({type(err).__name__})",
        ) from None
    if cloud.ndim != 2 or cloud.shape[1] != 3 or not np.issubdtype(cloud.dtype, np.floating):
        raise InputError(
            pair.cloud_file, f"expected a float array (N, 3), found {cloud.dtype} {cloud.shape}"
        )
    if len(cloud) == 0:
        raise InputError(pair.cloud_file, "expected a non-empty fragment, found 0 points")
    if not np.isfinite(cloud).all():
        raise InputError(pair.cloud_file, "expected finite points, found inf/NaN")
    _check_intrinsics_for(pair.intrinsics, size, f"{pair.image_file} intrinsics")
    if pair.image_normal_file is not None:
        check_normal_map_file(pair.image_normal_file, size, pair.intrinsics)
    if not 0.0 <= pair.overlap <= 1.0:
        raise InputError(pair.cloud_file, f"expected an overlap in [0, 1], found {pair.overlap}")
    return cloud, depth


def check_frame(frame: Frame) -> np.ndarray:
    """The per-frame checks that ``data check`` and ``data prepare`` both apply: pose rigid, depth
    readable, colour readable and of the depth's size (unless the colour is a separate camera),
    intrinsics sane for the depth size, a normal map beside the colour frame (if any) sane for the
    colour image (:func:`check_normal_map_file`). Returns the depth map (metres, 0 = none)."""
    check_rigid(frame.camera_to_world, f"{frame.depth_file} pose")
    depth = read_depth(
        frame.depth_file, frame.depth_scale, tuple(frame.depth_invalid), frame.max_depth
    )
    size = image_size(frame.color_file)
    if frame.color_intrinsics is None and size != depth.shape:
        raise InputError(
            frame.color_file,
            f"expected the size of its depth {frame.depth_file.name} "
            f"({depth.shape[1]}x{depth.shape[0]}), found {size[1]}x{size[0]}",
        )
    _check_intrinsics_for(frame.intrinsics, depth.shape, f"{frame.depth_file} intrinsics")
    from mincd_bench.data.normals import normal_map_path

    normal_map = normal_map_path(frame.color_file)
    if normal_map.is_file():
        k = frame.intrinsics if frame.color_intrinsics is None else frame.color_intrinsics
        check_normal_map_file(normal_map, size, k)
    return depth


def check_prepared(
    root: Path, collect: bool = False, residual_pairs: int = 10, progress: bool = False
) -> CheckReport:
    """Checks a prepared folder; the residual is measured on ``residual_pairs`` evenly spread pairs
    per split."""
    report = CheckReport(root=root, kind="prepared", format="prepared")
    problems = _Problems(collect, report)
    splits = [s for s in prepared.SPLITS if (root / "metadata" / f"{s}.pkl").is_file()]
    pairs_by_split: dict[str, list[prepared.PairMeta]] = {}
    ctx = prepared._Context(root)
    for split in splits:
        pairs_by_split[split] = []
        try:
            entries = prepared.read_entries(root, split, check_keys=False)
        except InputError as err:
            problems.add(err)
            continue
        for i, entry in enumerate(entries):
            try:
                pairs_by_split[split].append(prepared.entry_to_pair(ctx, split, i, entry))
            except InputError as err:
                problems.add(err)
    total = sum(len(p) for p in pairs_by_split.values())
    from rich.progress import Progress

    with Progress(disable=not progress) as bar:
        task = bar.add_task("check pairs", total=total)
        for pairs in pairs_by_split.values():
            sample = set(
                np.linspace(0, len(pairs) - 1, min(residual_pairs, len(pairs)))
                .round()
                .astype(int)
                .tolist()
            )
            for i, pair in enumerate(pairs):
                try:
                    cloud, depth = _check_pair(pair)
                    if i in sample:
                        report.residuals.append(
                            alignment_residual(cloud, pair.cloud_to_camera, depth, pair.intrinsics)
                        )
                except InputError as err:
                    problems.add(err)
                bar.advance(task)
    report.counts = {
        "pairs": {s: len(p) for s, p in pairs_by_split.items()},
        "scenes": {s: sorted({p.scene for p in ps}) for s, ps in pairs_by_split.items()},
        "datasets": sorted({p.dataset for ps in pairs_by_split.values() for p in ps}),
    }
    return report


def check_raw(
    root: Path, fmt_name: str = "auto", collect: bool = False, progress: bool = False
) -> CheckReport:
    """Checks a raw dataset folder of any registered format (every frame's files are decoded)."""
    fmt = resolve_format(root, fmt_name)
    report = CheckReport(root=root, kind="raw", format=fmt.name)
    problems = _Problems(collect, report)
    reader_problems: list[InputError] = []
    takes_problems = "problems" in inspect.signature(fmt.read).parameters
    kwargs = {"problems": reader_problems} if collect and takes_problems else {}
    try:
        sequences = fmt.read(root, **kwargs)
    except InputError as err:
        problems.add(err)
        sequences = []
    for err in reader_problems:
        problems.add(err)
    frames = [(s, f) for s in sequences for f in s.frames]
    with_depth: set[int] = set()  # sequences with at least one valid depth pixel
    from rich.progress import Progress

    with Progress(disable=not progress) as bar:
        task = bar.add_task("check frames", total=len(frames))
        for seq, frame in frames:
            try:
                if (check_frame(frame) > 0).any():
                    with_depth.add(id(seq))
            except InputError as err:
                problems.add(err)
            bar.advance(task)
    for seq in sequences:
        if (
            seq.frames
            and id(seq) not in with_depth
            and all(f.depth_file.is_file() for f in seq.frames)
        ):
            problems.add(
                InputError(
                    seq.frames[0].depth_file.parent,
                    f"expected valid depth in some frame, found "
                    f"none in any of its {len(seq.frames)} depth "
                    f"frames (all zero or invalid)",
                )
            )
    by_split: dict[str, int] = {}
    for seq in sequences:
        by_split[seq.split] = by_split.get(seq.split, 0) + len(seq.frames)
    report.counts = {
        "scenes": sorted({s.scene for s in sequences}),
        "sequences": len(sequences),
        "frames": by_split,
        "datasets": sorted({s.dataset for s in sequences}),
    }
    return report


def check_dataset(
    root: str | Path,
    fmt_name: str = "auto",
    collect: bool = False,
    residual_pairs: int = 10,
    progress: bool = False,
) -> CheckReport:
    """Checks ``root``: prepared when it has ``metadata/*.pkl``, else raw in format ``fmt_name``."""
    root = require_dir(root, "a dataset folder (raw, or prepared with metadata/*.pkl)")
    if fmt_name in ("auto", "prepared"):
        prepared.require_complete(root)
    if prepared.is_prepared(root) and fmt_name in ("auto", "prepared"):
        return check_prepared(root, collect, residual_pairs, progress)
    return check_raw(root, fmt_name, collect, progress)
