"""`data synth`: :func:`synthesize` renders a synthetic dataset offline, written in the 7-Scenes raw
layout.

Layout written (identical to the 7-Scenes release, which the raw reader and ``data prepare`` read)::

    OUT/dataset.json                          provenance ("synthetic": true, generator, seed, ...);
                                              its "image_size" is [W, H], as it always was
    OUT/<scene>/camera-intrinsics.txt         3x3 K
    OUT/<scene>/TrainSplit.txt, TestSplit.txt lines "sequenceK"
    OUT/<scene>/seq-XX/frame-XXXXXX.color.png 8-bit RGB
    OUT/<scene>/seq-XX/frame-XXXXXX.depth.png uint16 millimetres; no depth = 65535 (7-Scenes-like
                                              styles) or 0 (stand-ins)
    OUT/<scene>/seq-XX/frame-XXXXXX.pose.txt  4x4 camera-to-world, metres; camera x right, y down,
                                              z forward (OpenCV), as in 7-Scenes

Sequences and splits: :mod:`~mincd_bench.data.synthetic.catalogue`. Resumable: frames already on
disk are kept (a frame's pixels depend only on seed, scene, sequence and frame index).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from mincd_bench.atomic import atomic_write_bytes
from mincd_bench.data.synthetic.catalogue import (
    DATASETS,
    GENERATOR,
    IMAGE_SIZE,
    SYNTH_DATASETS,
    VERSION,
    dataset_name,
    intrinsics,
    scene_names,
    scene_style,
    sequence_sizes,
    splits,
)
from mincd_bench.data.synthetic.jobs import (
    RenderJob,
    format_matrix,
    frame_done,
    run_job,
    run_parallel,
)
from mincd_bench.data.synthetic.styles import STYLES
from mincd_bench.errors import InputError

JOB_FRAMES = 25  # frames per render job: a single sequence still keeps two workers busy


def _check_args(dataset, scenes, frames, sequences):
    if dataset not in SYNTH_DATASETS:
        raise InputError(
            "--dataset",
            f"expected one of {', '.join(SYNTH_DATASETS + ('all',))}, found {dataset!r}",
        )
    valid = scene_names(dataset)
    scenes = list(valid) if scenes is None else list(scenes)
    bad = [s for s in scenes if s not in valid]
    if bad or not scenes:
        raise InputError(
            "--scenes",
            f"expected scene names of {dataset} from {', '.join(valid)}, found {bad or 'none'}",
        )
    if int(frames) < 1:
        raise InputError(
            "--frames", f"expected a positive number of frames per scene, found {frames}"
        )
    n_seq = (
        (min(3, int(frames)) if dataset == "7scenes" else 1)
        if sequences is None
        else int(sequences)
    )
    if n_seq < 1 or n_seq > int(frames):
        raise InputError(
            "--sequences", f"expected 1 <= sequences <= frames ({frames}), found {n_seq}"
        )
    return list(dict.fromkeys(scenes)), int(frames), n_seq


def _manifest_size(image_size) -> list[int]:
    """``dataset.json``'s "image_size": ``[W, H]`` (the files written so far say so; resuming
    compares it)."""
    return [image_size[1], image_size[0]]


def _read_manifest(root: Path, seed: int, image_size, dataset: str) -> dict:
    path = root / "dataset.json"
    if not path.is_file():
        return {}
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(path, f"expected a dataset.json written by data synth: {err}") from None
    mine = {
        "generator": GENERATOR,
        "version": VERSION,
        "seed": seed,
        "image_size": _manifest_size(image_size),
        "dataset": dataset_name(dataset),
    }
    diff = {k: old.get(k) for k, v in mine.items() if old.get(k) != v}
    if diff:
        raise InputError(
            root,
            "expected an empty folder or one synthesised with the same settings "
            f"({', '.join(f'{k}={v!r}' for k, v in mine.items() if k in diff)}); it holds "
            f"{', '.join(f'{k}={v!r}' for k, v in diff.items())} - choose another --out or delete "
            f"it",
        )
    return old


def _prune(scene_dir: Path, sizes: list[int]) -> None:
    """Removes frames (and sequences) of an earlier, longer run of the same scene."""
    for seq_dir in scene_dir.glob("seq-*"):
        try:
            k = int(seq_dir.name[4:])
        except ValueError:
            continue
        keep = sizes[k - 1] if 1 <= k <= len(sizes) else 0
        for f in seq_dir.glob("frame-*.*"):
            try:
                idx = int(f.name[6:12])
            except ValueError:
                continue
            if idx >= keep and f.name.endswith((".color.png", ".depth.png", ".pose.txt")):
                f.unlink()
        if keep == 0 and not any(seq_dir.iterdir()):
            seq_dir.rmdir()


def _chunks(frames: list[int], size: int) -> list[tuple[int, ...]]:
    """Consecutive runs of at most ``size`` frames: one sequence is shared by both workers."""
    return [tuple(frames[i : i + size]) for i in range(0, len(frames), size)]


def _write_scene(
    root: Path,
    dataset: str,
    scene: str,
    frames: int,
    n_seq: int,
    image_size,
    layout: tuple[list[int], list[int], list[int]] | None = None,
) -> dict:
    """Writes a scene's intrinsics and split files and prunes surplus frames; returns its
    ``dataset.json`` entry. ``layout``: the scene's ``(frames per sequence, train, test)``
    instead of ``frames`` over ``n_seq`` split by the catalogue's rule."""
    sizes = sequence_sizes(frames, n_seq) if layout is None else list(layout[0])
    train, test = (
        splits(dataset, n_seq, scene) if layout is None else (list(layout[1]), list(layout[2]))
    )
    frames = sum(sizes)
    scene_dir = root / scene
    scene_dir.mkdir(exist_ok=True)
    k = intrinsics(dataset, scene, image_size)
    atomic_write_bytes(scene_dir / "camera-intrinsics.txt", format_matrix(k).encode())
    atomic_write_bytes(
        scene_dir / "TrainSplit.txt", "".join(f"sequence{i}\n" for i in train).encode()
    )
    atomic_write_bytes(
        scene_dir / "TestSplit.txt", "".join(f"sequence{i}\n" for i in test).encode()
    )
    _prune(scene_dir, sizes)
    style, _ = scene_style(dataset, scene)
    sensor = STYLES[style].sensor
    return {
        "style": style,
        "frames": frames,
        "sequences": {f"seq-{i + 1:02d}": n for i, n in enumerate(sizes)},
        "train": [f"sequence{i}" for i in train],
        "test": [f"sequence{i}" for i in test],
        "intrinsics": k.tolist(),
        "depth_invalid": sensor.invalid,
        "max_depth": sensor.max_depth,
    }


def _render(jobs: list[RenderJob], dataset: str, progress: bool, workers: int | None) -> int:
    """Runs the jobs (``workers`` processes, default 2; 1: in this process) with a progress bar."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    n_workers = max(1, min(workers if workers is not None else 2, os.cpu_count() or 1, len(jobs)))
    bar = Progress(
        TextColumn(f"synth {dataset_name(dataset)}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not progress,
        transient=False,
    )
    written = 0
    with bar:
        task = bar.add_task("frames", total=sum(len(j.frames) for j in jobs))
        if n_workers == 1:
            for job in jobs:
                written += run_job(job, lambda wrote: bar.advance(task, 1))
        else:
            written = run_parallel(jobs, n_workers, lambda wrote: bar.advance(task, 1))
    return written


def _synthesize_one(
    root: Path,
    dataset: str,
    scenes,
    frames,
    sequences,
    seed,
    progress,
    image_size,
    workers,
    only=None,
    layout=None,
    normals=False,
) -> dict:
    start = time.time()
    scenes, frames, n_seq = _check_args(dataset, scenes, frames, sequences)
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise InputError(root, "expected a folder for the synthetic dataset, found a file")
    old = _read_manifest(root, seed, image_size, dataset)
    root.mkdir(parents=True, exist_ok=True)
    sizes = sequence_sizes(frames, n_seq)
    scene_info = dict(old.get("scenes", {}))
    jobs, skipped = [], 0
    for scene in scenes:
        own = None if layout is None else layout.get(scene)
        scene_info[scene] = _write_scene(root, dataset, scene, frames, n_seq, image_size, own)
        for seq, n in enumerate(sizes if own is None else own[0], start=1):
            if only is not None and (scene, seq) not in only:
                continue
            seq_dir = root / scene / f"seq-{seq:02d}"
            todo = [f for f in range(n) if not frame_done(seq_dir, f, normals)]
            skipped += n - len(todo)
            jobs += [
                RenderJob(str(root), dataset, scene, seed, tuple(image_size), seq, chunk, normals)
                for chunk in _chunks(todo, JOB_FRAMES)
            ]
    manifest = {
        "generator": GENERATOR,
        "version": VERSION,
        "dataset": dataset_name(dataset),
        "name": dataset_name(dataset),
        "synthetic": True,
        "overlap_threshold": 0.3 if dataset == "rgbdv2-like" else 0.5,
        "note": "Rendered by mincd-bench; a synthetic stand-in, not the real dataset it is named "
        "after.",
        "seed": seed,
        "styles": sorted({v["style"] for v in scene_info.values()}),
        "image_size": _manifest_size(image_size),
        "frames": frames,
        "depth_scale": 1000.0,
        "camera_convention": "camera-to-world, x right, y down, z forward",
        "scenes": dict(sorted(scene_info.items())),
        "complete": False,
    }
    manifest["intrinsics"] = scene_info[scenes[0]]["intrinsics"]
    atomic_write_bytes(root / "dataset.json", json.dumps(manifest, indent=2).encode())
    written = _render(jobs, dataset, progress, workers)
    manifest["complete"] = only is None  # a subset of the sequences: a later call renders the rest
    atomic_write_bytes(root / "dataset.json", json.dumps(manifest, indent=2).encode())
    return {
        "dataset": dataset_name(dataset),
        "root": str(root),
        "frames": {s: frames for s in scenes},
        "sequences": sizes,
        "rendered": written,
        "skipped": skipped,
        "wall_s": round(time.time() - start, 2),
    }


def synthesize(
    out: Path,
    dataset: str = "7scenes",
    scenes: list[str] | None = None,
    frames: int = 100,
    sequences: int | None = None,
    seed: int = 0,
    progress: bool = True,
    *,
    only: set[tuple[str, int]] | None = None,
    layout: dict[str, tuple[list[int], list[int], list[int]]] | None = None,
    normals: bool = False,
    _image_size: tuple[int, int] = IMAGE_SIZE,
    _workers: int | None = None,
) -> dict:
    """Renders a synthetic dataset in the 7-Scenes raw layout under ``out``; resumable.

    Args:
        out: dataset root (holds ``dataset.json`` and one folder per scene); for
            ``dataset="all"`` the parent of ``synthetic-<name>`` roots, one per dataset.
        dataset: ``7scenes`` (styles chess, fire, heads, office, pumpkin, kitchen, stairs),
            ``rgbdv2-like``, ``scannet-like``, ``realsense-like`` (scenes S1..S7) or ``all``.
        scenes: subset of the dataset's scene names (default: all).
        frames: frames per scene, split over the sequences (see the catalogue's docstring).
        sequences: sequences per scene (default 3 for 7scenes: 2 train + 1 test; 1 for stand-ins).
        seed: everything (scenes, trajectories, noise) is a function of it; same seed, same bytes.
        progress: show a progress bar.
        only: render only these ``(scene, sequence number)`` (1-based) of the layout; the layout
            (split files, ``dataset.json``) is written whole, ``"complete": false``.
        layout: scene -> ``(frames per sequence, train, test sequence numbers)``, for the scenes
            whose sequences are not ``frames`` over ``sequences`` split by the catalogue's rule
            (a grown default, :func:`~mincd_bench.data.synthetic.catalogue.grown_layout`).
        normals: also write each frame's exact camera-frame normal map (``frame-XXXXXX.normal.png``,
            :mod:`mincd_bench.data.normals`), read by ``data.image_normals=rendered``; frames
            already rendered without one get it alone, their images unchanged.
        _image_size: ``(H, W)``; tests only (the 7-Scenes layout is 480x640).
        _workers: processes (default 2; 1 renders in this process).

    Returns:
        ``{"dataset", "root", "frames" {scene: n}, "sequences" [sizes], "rendered", "skipped",
        "wall_s"}``; for ``all``: ``{"datasets": {name: that}, "wall_s"}``. Frames already on
        disk are skipped, so an interrupted run resumes.
    """
    if dataset == "all":
        if scenes:
            raise InputError(
                "--scenes",
                "expected no scene list with --dataset all (scene names differ per dataset)",
            )
        start = time.time()
        parts = {
            d: _synthesize_one(
                Path(out) / dataset_name(d),
                d,
                None,
                frames,
                sequences,
                seed,
                progress,
                _image_size,
                _workers,
                normals=normals,
            )
            for d in DATASETS
        }
        return {"datasets": parts, "wall_s": round(time.time() - start, 2)}
    return _synthesize_one(
        Path(out),
        dataset,
        scenes,
        frames,
        sequences,
        seed,
        progress,
        _image_size,
        _workers,
        None if only is None else set(only),
        layout,
        normals,
    )
