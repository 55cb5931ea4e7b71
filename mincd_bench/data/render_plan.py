"""What a run needs of a synthetic stand-in, planned and done: the frames still to render and the
sequences still to prepare (:class:`DataPlan`, announced with an estimate first), then the render
and the prepare, resumable, one process at a time per stand-in (:func:`ensure_synthetic`).

A prepared folder records the spec it was built from (``synthetic-spec.json``) and the sequences
prepared so far (``synthetic-parts.json``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mincd_bench.data.prepared import is_prepared
from mincd_bench.data.rates import (
    BUILD_S_PER_SCENE,
    START_S,
    Rates,
    cores,
    load,
    rates,
    slowdown,
)
from mincd_bench.data.rates import record as record_rate
from mincd_bench.data.standins import ALIASES, SYNTHETIC, data_home
from mincd_bench.data.summary import PrepareSummary
from mincd_bench.errors import InputError

SPEC_FILE = "synthetic-spec.json"


# the sequences prepared so far (absent: all, if summary.json says complete)
PARTS_FILE = "synthetic-parts.json"

# What a caller needs of a dataset: split ("train" = its train and val pairs, "test") -> scene names
# (None: every scene). ``None`` instead of a dict: everything.
Need = "dict[str, tuple[str, ...] | None] | None"


def _seq_key(scene: str, seq: int) -> str:
    return f"{scene}/seq-{seq:02d}"


@dataclass
class DataPlan:
    """What :func:`ensure_synthetic` has to do for a need: the frames still to render, the
    sequences still to prepare, and an estimate of how long that takes here."""

    name: str
    raw: Path
    prepared: Path
    rebuild: bool  # the prepared pairs are of another spec: deleted first
    sequences: list[tuple[str, int]]  # every (scene, sequence) the need covers
    render: dict[tuple[str, int], int]  # (scene, sequence) -> frames missing
    prepare: dict[tuple[str, int], int]  # (scene, sequence) -> fragments to prepare
    total_frames: int  # of the whole default (every scene and sequence)
    full: bool  # the need covers every sequence
    workers: int
    parts: set[str] | None = None  # the sequences prepared before (None: all)

    @property
    def frames(self) -> int:
        return sum(self.render.values())

    @property
    def fragments(self) -> int:
        return sum(self.prepare.values())

    @property
    def whole(self) -> bool:
        """Every sequence, none prepared before: one render and one prepare of the whole default
        (otherwise only the sequences still to prepare, so that no prepared one needs its
        frames)."""
        return self.full and self.parts == set()

    @property
    def done(self) -> bool:
        return not self.render and not self.prepare and not self.rebuild

    def estimate_s(self, load_now: float | None = None, r: Rates | None = None) -> float:
        """Seconds to render and prepare here: the rates measured on this machine (``r``: read
        from the data root; the defaults before any, :mod:`mincd_bench.data.rates`), slowed by the
        load now (``load_now``: the machine's)."""
        if self.done:
            return 0.0
        r = rates(data_home()) if r is None else r
        load_now = load() if load_now is None else load_now
        scenes = len({scene for scene, _ in self.render})
        render = (
            (self.frames * r.render_s_per_frame + (scenes + self.workers - 1) * BUILD_S_PER_SCENE)
            / self.workers
            * slowdown(self.workers, load_now)
        )
        processes = self.prepare_processes
        prepare = (
            self.fragments * r.prepare_s_per_fragment / processes * slowdown(processes, load_now)
        )
        return START_S + render + prepare

    @property
    def prepare_processes(self) -> int:
        return max(1, min(self.workers, len(self.prepare)))

    def describe(self) -> str:
        """The announcement: what will be rendered and prepared, where, roughly how long, and that
        it may be interrupted."""
        if self.done:
            return f"{self.name}: rendered and prepared ({_where(self.prepared)})"
        which = (
            "every sequence"
            if self.full
            else f"the {len(self.sequences)} sequences asked for ({_covered(self.sequences)})"
        )
        lines = []
        if self.frames:
            lines.append(
                f"{self.name}: rendering {self.frames} of its {self.total_frames} frames, {which}, "
                f"at 640x480 in {self.workers} processes into {_where(self.raw)}"
            )
            lines.append(
                f"then preparing {self.fragments} fragments ({len(self.prepare)} sequences) into "
                f"{_where(self.prepared)}"
            )
        else:
            lines.append(
                f"{self.name}: preparing {self.fragments} fragments ({len(self.prepare)} "
                f"sequences, {which}) into {_where(self.prepared)}"
            )
        r, load_now = rates(data_home()), load()
        where = "measured on this machine" if r.measured else "of a 2-core CPU, none measured here"
        lines.append(
            f"about {max(1, round(self.estimate_s(load_now, r) / 60))} min here (rates {where}: "
            f"{r.render_s_per_frame:.2f} s per frame, {r.prepare_s_per_fragment:.2f} s per "
            f"fragment, per process, with a load of {load_now:.1f} on {cores()} cores now); safe "
            f"to interrupt: a rerun continues where it stopped"
        )
        return "\n  ".join(lines)


def _where(path: Path) -> str:
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _span(numbers: list[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``1-3,5``."""
    out, run = [], [numbers[0]]
    for n in numbers[1:]:
        if n == run[-1] + 1:
            run.append(n)
        else:
            out.append(run)
            run = [n]
    out.append(run)
    return ",".join(f"{r[0]}-{r[-1]}" if len(r) > 2 else ",".join(map(str, r)) for r in out)


def _covered(sequences: list[tuple[str, int]]) -> str:
    """``office 1-5; chess, fire 5``: scenes with the same sequence numbers together, in layout
    order."""
    by_scene: dict[str, list[int]] = {}
    for scene, seq in sequences:
        by_scene.setdefault(scene, []).append(seq)
    groups: dict[str, list[str]] = {}
    for scene, seqs in by_scene.items():
        groups.setdefault(_span(sorted(seqs)), []).append(scene)
    order = sorted(groups.items(), key=lambda kv: -len(kv[0]))
    return "; ".join(f"{', '.join(scenes)} {span}" for span, scenes in order)


def _layout(name: str) -> tuple[list[str], dict[str, tuple[list[int], list[int], list[int]]]]:
    """``(scenes, scene -> (frames per sequence, train, test sequence numbers))``."""
    from mincd_bench.data import synthetic

    default = SYNTHETIC[name]
    dataset, frames = default.dataset, default.frames
    n_seq = default.sequences or (min(3, frames) if dataset == "7scenes" else 1)
    scenes = list(synthetic.scene_names(dataset))
    sizes = synthetic.sequence_sizes(frames, n_seq)
    grown = default.layout() or {}
    return scenes, {
        scene: grown.get(scene) or (sizes, *synthetic.splits(dataset, n_seq, scene))
        for scene in scenes
    }


def _needed(name: str, need) -> list[tuple[str, int]]:
    """The (scene, sequence) a need covers, in layout order; an unknown scene is an InputError."""
    scenes, layout = _layout(name)
    if need is None:
        return [(scene, seq) for scene in scenes for seq in range(1, len(layout[scene][0]) + 1)]
    wanted: set[tuple[str, int]] = set()
    for split, names in need.items():
        if split not in ("train", "test"):
            raise ValueError(f"need: expected the splits train or test, found {split!r}")
        names = scenes if names is None else list(names)
        unknown = [n for n in names if n not in scenes]
        if unknown:
            raise InputError(unknown[0], f"expected a scene of {name} ({', '.join(scenes)})")
        for scene in names:
            wanted.update((scene, seq) for seq in layout[scene][1 if split == "train" else 2])
    return [
        (scene, seq)
        for scene in scenes
        for seq in range(1, len(layout[scene][0]) + 1)
        if (scene, seq) in wanted
    ]


def _grown(current: dict[str, Any] | None, record: dict[str, Any]) -> bool:
    """Whether ``current`` is ``record`` with fewer pretraining rooms a style: a set that grew keeps
    its rooms (a room's seed and scene index do not depend on the room count), so what is prepared
    of them stays and only the new rooms are rendered and prepared."""
    if current is None or "rooms" not in record or not isinstance(current.get("rooms"), int):
        return False
    rest = {k: v for k, v in current.items() if k != "rooms"}
    return (
        rest == {k: v for k, v in record.items() if k != "rooms"}
        and current["rooms"] < record["rooms"]
    )


def _refuse_newer(prepared: Path, current: dict | None, record: dict) -> None:
    """InputError when the folder's spec is of a later stand-in or renderer version than this
    code's: an older checkout on the same data root must not take the newer pairs for stale ones and
    delete them."""
    if not isinstance(current, dict):
        return

    def number(v) -> tuple[int, ...]:  # 2, "1.0": a version as numbers
        try:
            return tuple(int(x) for x in str(v).split("."))
        except ValueError:
            return ()

    for key, what in (("version", "stand-in"), ("renderer_version", "renderer")):
        theirs, mine = current.get(key) or 1, record.get(key) or 1
        if number(theirs) > number(mine):
            raise InputError(
                prepared / SPEC_FILE,
                f"expected the {what} version of this code ({mine}) or an earlier one, found "
                f"{theirs}: prepared by a later mincd-bench; give this checkout a data root of its "
                "own (MINCD_DATA) so that nothing there is rebuilt",
            )


def _older_format(prepared: Path) -> bool:
    """Whether ``prepared/prepare.json`` names a prepared format older than ``PREPARED_FORMAT``."""
    from mincd_bench.data.prepare import PREPARED_FORMAT

    try:
        return (
            int(json.loads((prepared / "prepare.json").read_text()).get("format_version", 1))
            < PREPARED_FORMAT
        )
    except (OSError, ValueError):
        return False


def _prepared_parts(name: str, prepared: Path, rooms_before: int | None) -> set[str] | None:
    """The sequences prepared so far into a folder of the current spec, or of the same set with
    ``rooms_before`` rooms a style (it grew since); None = all of them (a folder a full prepare
    completed); none of a folder of an older prepared format."""
    if not is_prepared(prepared) or _older_format(prepared):
        return set()  # an older prepared format: a prepare into it upgrades what is there in place
    path = prepared / PARTS_FILE
    if path.is_file():
        return set(json.loads(path.read_text()).get("sequences", []))
    summary = PrepareSummary.read(prepared)
    if summary is None or not summary.complete:
        return set()
    if rooms_before is None:
        return None
    from mincd_bench.data.synthetic.catalogue import pretrain_room

    # complete for the rooms it had: every sequence of those
    return {
        _seq_key(scene, seq)
        for scene, seq in _needed(name, None)
        if pretrain_room(scene) < rooms_before
    }


def plan_synthetic(name: str, need=None) -> DataPlan:
    """What :func:`ensure_synthetic` would render and prepare for ``need`` (nothing is written)."""
    from mincd_bench.data.prepare import PrepareOptions, fragment_starts
    from mincd_bench.data.synthetic import frame_done

    name = ALIASES.get(name, name)
    default = SYNTHETIC[name]
    record = default.spec()
    raw, prepared = data_home() / name, data_home() / f"{name}-prepared"
    spec_path = prepared / SPEC_FILE
    current = json.loads(spec_path.read_text()) if spec_path.is_file() else None
    _refuse_newer(prepared, current, record)
    scenes, layout = _layout(name)
    sequences = _needed(name, need)
    grown = _grown(current, record)
    kept = current == record or grown
    parts = _prepared_parts(name, prepared, current["rooms"] if grown else None) if kept else set()
    render, todo = {}, {}
    for scene, seq in sequences:
        if parts is None or _seq_key(scene, seq) in parts:  # None: a complete folder
            continue
        n = layout[scene][0][seq - 1]
        seq_dir = raw / scene / f"seq-{seq:02d}"
        missing = n if not seq_dir.is_dir() else sum(not frame_done(seq_dir, f) for f in range(n))
        if missing:
            render[(scene, seq)] = missing
        todo[(scene, seq)] = len(
            fragment_starts(n, PrepareOptions.fragment_frames, default.fragment_stride)
        )
    return DataPlan(
        name,
        raw,
        prepared,
        prepared.exists() and not kept,
        sequences,
        render,
        todo,
        total_frames=sum(sum(layout[scene][0]) for scene in scenes),
        full=len(sequences) == sum(len(layout[scene][0]) for scene in scenes),
        workers=max(1, min(2, os.cpu_count() or 1)),
        parts=parts,
    )


def ensure_synthetic(
    name: str, progress: bool = True, need=None, announce: bool | None = None
) -> Path:
    """Renders and prepares what ``need`` asks of a synthetic stand-in unless it is there; returns
    the prepared root.

    ``need`` (split -> scenes, see :data:`Need`; None = everything) lets a run render only the
    sequences it reads: its train scenes' train sequences and its test scenes' test sequence. The
    rest is rendered when a later run asks for it; pairs are the same either way (every sequence is
    rendered and prepared on its own) and the metadata holds every pair prepared so far.

    The prepared folder records the spec it was built from (``synthetic-spec.json``) and the
    sequences prepared so far (``synthetic-parts.json``); when the spec changes (a release that
    renders more frames, say), the render is extended (frames already on disk are kept) and the
    pairs are prepared afresh; an interrupted render or prepare resumes. Before any work it prints
    :meth:`DataPlan.describe` (``announce``, default: with ``progress``). One process at a time
    (a file lock beside the data); one that finds the work done returns without locking.
    """
    import shutil

    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.synthetic import synthesize
    from mincd_bench.file_lock import file_lock

    name = ALIASES.get(name, name)
    plan = plan_synthetic(name, need)
    if plan.done:
        return plan.prepared
    with file_lock(data_home() / ".locks" / f"{name}.lock", f"the render of {name}"):
        plan = plan_synthetic(name, need)  # another process may have done it meanwhile
        if plan.done:
            return plan.prepared
        if progress if announce is None else announce:
            from mincd_bench.log import info

            info(plan.describe())
        default = SYNTHETIC[name]
        prepared = plan.prepared
        if plan.rebuild:
            shutil.rmtree(prepared)  # pairs of another spec (or of a release before spec files)
        grown = {"layout": default.layout()} if default.extra else {}
        start, load_at_start = time.perf_counter(), load()
        synthesize(
            plan.raw,
            dataset=default.dataset,
            frames=default.frames,
            sequences=default.sequences,
            seed=default.seed,
            progress=progress,  # resumable: frames already written are skipped
            only=None if plan.whole else set(plan.prepare),
            **grown,
        )  # what is prepared needs no frames
        record_rate(
            data_home(),
            "render_s_per_frame",
            time.perf_counter() - start,
            plan.frames,
            plan.workers,
            load_at_start,
        )
        prepared.mkdir(parents=True, exist_ok=True)
        (prepared / SPEC_FILE).write_text(
            json.dumps(default.spec(), indent=2)
        )  # before preparing: a prepare resumes
        opts = PrepareOptions(
            fragment_stride=default.fragment_stride,
            val_every=default.val_every,
            voxel=default.voxel,
            overlap_threshold=default.overlap_threshold,
        )
        keys = [_seq_key(scene, seq) for scene, seq in plan.prepare]
        if (
            not plan.whole
        ):  # first, so that a prepare cut short is never taken for a complete folder
            (prepared / PARTS_FILE).write_text(
                json.dumps({"sequences": sorted(plan.parts or ())}, indent=2)
            )
        start, load_at_start = time.perf_counter(), load()
        prepare_dataset(
            plan.raw,
            prepared,
            opts,
            progress=progress,
            **({} if plan.whole else {"sequences": keys}),
        )
        record_rate(
            data_home(),
            "prepare_s_per_fragment",
            time.perf_counter() - start,
            plan.fragments,
            plan.prepare_processes,
            load_at_start,
        )
        parts = sorted(set(plan.parts or ()) | set(keys))  # plan.parts is empty after a rebuild
        every = len(_needed(name, None))
        if not plan.whole and len(parts) < every:
            (prepared / PARTS_FILE).write_text(json.dumps({"sequences": parts}, indent=2))
            summary = PrepareSummary.read(
                prepared
            )  # prepare called it complete: complete for what was asked
            dataclasses.replace(
                summary, complete=False, sequences_prepared=len(parts), sequences=every
            ).write(prepared)
        else:
            (prepared / PARTS_FILE).unlink(
                missing_ok=True
            )  # every sequence: summary.json says complete
    return prepared
