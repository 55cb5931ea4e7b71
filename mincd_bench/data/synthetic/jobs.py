"""Render jobs: the missing frames of a run of one sequence, rendered and written as 7-Scenes
frame files, in this process or in worker processes that share a job list.

A worker keeps the last two scenes it built (:func:`scene_runtime`) and each sequence's camera
loop, so it builds each scene once as long as it stays on few scenes (the two workers take jobs
from opposite ends of the list).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mincd_bench.atomic import atomic_write_bytes
from mincd_bench.data.normals import normal_map_path, write_normal_map
from mincd_bench.data.synthetic.catalogue import intrinsics, scene_style
from mincd_bench.data.synthetic.render import render, render_normals
from mincd_bench.data.synthetic.runtime import SceneRuntime
from mincd_bench.data.synthetic.seeds import frame_rng
from mincd_bench.data.synthetic.styles import build_scene
from mincd_bench.data.synthetic.trajectory import trajectory
from mincd_bench.processes import one_thread_per_process

_PNG = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_RLE,
]  # fast, small


def format_matrix(m: np.ndarray) -> str:
    """Rows of tab-separated ``%.7e`` values, the 7-Scenes text format of poses."""
    return "".join("\t".join(f"{v:.7e}" for v in row) + "\t\n" for row in np.asarray(m, np.float64))


def frame_paths(seq_dir: Path, frame: int) -> tuple[Path, Path, Path]:
    stem = seq_dir / f"frame-{frame:06d}"
    return Path(f"{stem}.color.png"), Path(f"{stem}.depth.png"), Path(f"{stem}.pose.txt")


def frame_done(seq_dir: Path, frame: int, normals: bool = False) -> bool:
    """Whether frame ``frame`` of a sequence folder is complete (its three files are there, and its
    normal map when ``normals``)."""
    paths = frame_paths(seq_dir, frame)
    return all(p.is_file() for p in paths) and (not normals or normal_map_path(paths[0]).is_file())


@dataclass(frozen=True)
class RenderJob:
    """Frames ``frames`` of sequence ``sequence`` of a scene, rendered at ``image_size = (H, W)``
    into the dataset root ``root``; ``normals``: with each frame's exact normal map
    (``frame-XXXXXX.normal.png``, :mod:`mincd_bench.data.normals`)."""

    root: str
    dataset: str
    scene: str
    seed: int
    image_size: tuple[int, int]
    sequence: int
    frames: tuple[int, ...]
    normals: bool = False


_RUNTIMES: OrderedDict = OrderedDict()
_THREADS = 0  # open3d threads of the scenes this process builds (0: all; 1 in a worker)


def scene_runtime(dataset, scene, seed, image_size) -> tuple[SceneRuntime, dict]:
    """``(runtime, sequence -> Trajectory)`` of a scene at ``image_size = (H, W)``, cached (two
    scenes)."""
    key = (dataset, scene, seed, tuple(image_size))
    if key not in _RUNTIMES:
        style, index = scene_style(dataset, scene)
        spec = build_scene(style, seed, scene, index)
        _RUNTIMES[key] = (
            SceneRuntime(spec, image_size, intrinsics(dataset, scene, image_size), _THREADS),
            {},
        )
        while len(_RUNTIMES) > 2:
            _RUNTIMES.popitem(last=False)
    _RUNTIMES.move_to_end(key)
    return _RUNTIMES[key]


def run_job(job: RenderJob, on_frame=None) -> int:
    """Renders and writes the missing frames of a job; ``on_frame(wrote)`` after each frame. A frame
    whose images are there and only its normal map is missing gets the normal map alone (the rays
    are cast again; the images' bytes stay)."""
    rt, paths = scene_runtime(job.dataset, job.scene, job.seed, job.image_size)
    if job.sequence not in paths:
        paths[job.sequence] = trajectory(rt.spec, job.seed, job.sequence)
    traj = paths[job.sequence]
    seq_dir = Path(job.root) / job.scene / f"seq-{job.sequence:02d}"
    seq_dir.mkdir(parents=True, exist_ok=True)
    done = 0
    for frame in job.frames:
        wrote = not frame_done(seq_dir, frame, job.normals)
        if wrote and job.normals:
            write_normal_map(
                normal_map_path(frame_paths(seq_dir, frame)[0]),
                render_normals(rt, traj.pose(frame)),
            )
        if wrote and not frame_done(seq_dir, frame):
            pose = traj.pose(frame)
            rgb, depth = render(
                rt, pose, frame_rng(job.seed, job.dataset, job.scene, job.sequence, frame)
            )
            color_path, depth_path, pose_path = frame_paths(seq_dir, frame)
            atomic_write_bytes(
                color_path,
                cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), _PNG)[1].tobytes(),
            )
            atomic_write_bytes(depth_path, cv2.imencode(".png", depth, _PNG)[1].tobytes())
            atomic_write_bytes(
                pose_path, format_matrix(pose).encode()
            )  # last: a frame with a pose is complete
            done += 1
        if on_frame is not None:
            on_frame(wrote)
    return done


def single_threaded() -> None:
    """This process renders on one thread: the open3d scenes it builds from now on, and OpenCV
    (what a render worker does; a benchmark calls it to time one core)."""
    global _THREADS
    _THREADS = 1
    cv2.setNumThreads(1)


def _worker_main(jobs, cursor, queue, from_back: bool) -> None:
    """Worker process: takes jobs from one end of the list (the other worker takes the other
    end), so each worker stays on few scenes and builds each of them once."""
    import traceback

    single_threaded()
    try:
        while True:
            with cursor.get_lock():
                if cursor[0] > cursor[1]:
                    break
                if from_back:
                    i = cursor[1]
                    cursor[1] -= 1
                else:
                    i = cursor[0]
                    cursor[0] += 1
            run_job(jobs[i], lambda wrote: queue.put(("frame", int(wrote))))
        queue.put(("done", 0))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises
        queue.put(("error", traceback.format_exc()))


def run_parallel(jobs: list[RenderJob], workers: int, advance) -> int:
    """Runs ``jobs`` in ``workers`` spawned processes; ``advance(wrote)`` per frame; returns frames
    written."""
    import multiprocessing as mp
    import queue as queue_mod

    ctx = mp.get_context("spawn")
    cursor = ctx.Array("i", [0, len(jobs) - 1])
    queue = ctx.Queue()
    procs = [
        ctx.Process(target=_worker_main, args=(jobs, cursor, queue, k % 2 == 1), daemon=True)
        for k in range(workers)
    ]
    with one_thread_per_process():
        for proc in procs:
            proc.start()
    written, finished = 0, 0
    try:
        while finished < workers:
            try:
                kind, value = queue.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [p for p in procs if not p.is_alive() and p.exitcode not in (0, None)]
                if dead:
                    raise RuntimeError(
                        f"synth worker exited with code {dead[0].exitcode}"
                    ) from None
                continue
            if kind == "frame":
                written += value
                advance(value)
            elif kind == "done":
                finished += 1
            else:
                raise RuntimeError(f"synth worker failed:\n{value}")
    finally:
        for proc in procs:
            if proc.is_alive() and finished < workers:
                proc.terminate()
            proc.join()
    return written
