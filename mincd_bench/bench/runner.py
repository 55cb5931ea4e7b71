"""Plans the runs of paper tables, reuses every finished run, executes the rest, renders the tables.

A table's cells name runs by ``(method, setting, variant, seed)`` (:class:`RunKey`); each becomes a
:class:`~mincd_bench.bench.records.RunSpec` whose record, if it exists, is reused (same id). A run
that cannot be made here is *blocked* with the reason the table prints ("method `bpnp` not
implemented yet", "needs the ScanNet path (--data-scannet PATH)", a config key that does not
exist). Records are written atomically when a run finishes, so a killed table resumes where it
stopped and never redoes a finished run.

The executor is injected: ``executor(spec, progress=bool) -> RunRecord`` (default
:func:`mincd_bench.bench.execute.execute`, imported when first needed). It must not write the
record; :func:`run_one` does, in the process that ran it. ``jobs > 1`` runs independent runs in
parallel local processes (spawned, so the executor must be importable by name), each pinned to one
GPU when there are GPUs; ``launcher="slurm"`` submits them as a submitit job array
(``"submitit-local"``: submitit's local executor, for trying the same path without a cluster).
Where runs go is planned in :mod:`mincd_bench.bench.placement`; the dry run prints that plan too.
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

from mincd_bench.bench.placement import (SlurmOptions, describe_local, describe_submitit, gpu_slots,
                                         submitit_parameters, visible_gpus)
from mincd_bench.bench.lock import run_lock
from mincd_bench.bench.records import (RunRecord, RunSpec, atomic_write_text, find_record, record_path, results_dir,
                                       run_dir, write_record)
from mincd_bench.bench.specs import DATASETS, STANDINS, DataSources, TableSpec, Variant, scene_matches
from mincd_bench.errors import InputError

Executor = Callable[..., RunRecord]
LAUNCHERS = ("local", "slurm", "submitit-local")


@dataclass(frozen=True)
class RunKey:
    """How a table cell names a run; ``variant`` ``""`` = no overrides."""

    method: str
    setting: str
    variant: str
    seed: int


@dataclass
class PlannedRun:
    """A run a table needs: ``done`` (its record exists), ``todo`` or ``blocked`` (``reason``)."""

    key: RunKey
    spec: RunSpec | None
    status: str
    reason: str = ""
    what: str = ""

    def describe(self) -> str:
        variant = f" [{self.key.variant}]" if self.key.variant else ""
        return f"{self.key.method}{variant} · {self.what} · seed {self.key.seed}"


@dataclass
class TablePlan:
    table: TableSpec
    runs: dict[RunKey, PlannedRun]

    def distinct(self) -> list[PlannedRun]:
        """One entry per distinct run (cells of several settings may name the same run, e.g. the oracle)."""
        seen, out = set(), []
        for run in self.runs.values():
            ident = (run.describe(), run.reason) if run.status == "blocked" else run.spec.run_id
            if ident not in seen:
                seen.add(ident)
                out.append(run)
        return out


def methods_available() -> frozenset[str]:
    """The method registry (``mincd_bench.methods.available_methods``); only ``oracle`` if it is missing."""
    try:
        from mincd_bench.methods import available_methods
    except ImportError:
        return frozenset({"oracle"})
    return frozenset(available_methods())


@lru_cache(maxsize=256)
def config_problem(profile: str, overrides: tuple[str, ...], needs: tuple[str, ...] = ()) -> str | None:
    """Why ``overrides`` cannot apply to ``profile`` (an unknown key), or a ``needs`` key that is null."""
    from mincd_bench.config import load_config

    try:
        cfg = load_config(profile, overrides)
    except InputError as err:
        return f"config: {err.expected} ({err.where}) in profile {profile}"
    for key in needs:
        node: Any = cfg
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is None:
            return f"needs config `{key}` (set it in the profile)"
    return None


def list_scenes(source: str) -> dict[str, list[str]]:
    """Split -> scene names of a prepared dataset folder (real data only)."""
    from mincd_bench.data.prepared import available_scenes

    return available_scenes(source)


@dataclass
class Environment:
    """Everything a plan depends on besides the table specs (injectable for tests)."""

    sources: DataSources = field(default_factory=DataSources)
    profile: str = "cpu"
    seeds: tuple[int, ...] = (0,)
    overrides: tuple[str, ...] = ()  # added to every run (the table command's Trainer options)
    available: frozenset[str] | None = None
    check_config: Callable[[str, tuple[str, ...], tuple[str, ...]], str | None] = config_problem
    scene_lister: Callable[[str], dict[str, list[str]]] = list_scenes

    def methods(self) -> frozenset[str]:
        if self.available is None:
            self.available = methods_available()
        return self.available


def _resolve_scenes(env: Environment, source: str, split: str, wanted: tuple[str, ...]) -> tuple[tuple[str, ...], str]:
    """Table scene names -> the data's names (``kitchen`` -> ``redkitchen``) for a real path; or a reason."""
    if not wanted or source in STANDINS:
        return wanted, ""
    try:
        present = env.scene_lister(source).get(split, [])
    except InputError as err:
        return (), f"{err}"
    except ImportError:
        return wanted, ""
    out = []
    for s in wanted:
        hit = next((p for p in present if scene_matches(s, p)), None)
        if hit is None:
            return (), f"scene `{s}` is not in the {split} split of {source} (it has {', '.join(present) or 'none'})"
        out.append(hit)
    return tuple(out), ""


def plan_run(table: TableSpec, key: RunKey, env: Environment) -> PlannedRun:
    """The :class:`PlannedRun` of one key (blocked with a reason when it cannot run here)."""
    setting = table.settings[key.setting]
    variant = table.variants.get(key.variant) or Variant("")
    oracle = key.method == "oracle"
    what = (f"test {setting.test.describe()}" if oracle else
            f"train {setting.train.describe()} → test {setting.test.describe()}")

    def blocked(reason: str, spec: RunSpec | None = None) -> PlannedRun:
        return PlannedRun(key, spec, "blocked", reason, what)

    if key.method not in env.methods():
        return blocked(f"method `{key.method}` not implemented yet")
    src = env.sources
    train_src, test_src = src.source(setting.train.dataset), src.source(setting.test.dataset)
    if not oracle and train_src is None:
        return blocked(src.missing(setting.train.dataset))
    if test_src is None:
        return blocked(src.missing(setting.test.dataset))
    train: tuple[str, ...] = ()
    if not oracle:
        train, why = _resolve_scenes(env, train_src, "train", setting.train.scenes)
        if why:
            return blocked(why)
    test, why = _resolve_scenes(env, test_src, "test", setting.test.scenes)
    if why:
        return blocked(why)
    data = test_src if oracle else train_src
    spec = RunSpec(method=key.method, train=train, test=test, data=data, profile=env.profile, seed=key.seed,
                   overrides=tuple(variant.overrides) + tuple(env.overrides), test_data="" if test_src == data else test_src)
    problem = env.check_config(env.profile, spec.overrides, variant.needs)
    if problem:
        return blocked(problem, spec)
    return PlannedRun(key, spec, "done" if record_path(spec).is_file() else "todo", "", what)


def plan_table(table: TableSpec, env: Environment) -> TablePlan:
    """Every run the table's cells need, for every seed, in layout order."""
    runs: dict[RunKey, PlannedRun] = {}
    for _, _, _, _, _, cell in table.cells():
        if cell.source != "run" or cell.method is None:
            continue
        for seed in env.seeds:
            key = RunKey(cell.method, cell.setting, cell.variant or "", seed)
            if key not in runs:
                runs[key] = plan_run(table, key, env)
    return TablePlan(table, runs)


def run_one(executor: Executor, spec: RunSpec, progress: bool = False) -> tuple[str, RunRecord | None, str | None]:
    """Executes one spec and writes its record atomically; ``(run_id, record, None)`` or ``(run_id, None, error)``.

    It holds the run's lock (:mod:`mincd_bench.bench.lock`) throughout: a run another process is
    executing is waited for, and its record reused.

    An exception is caught (the other runs go on) and its traceback kept in ``runs/<id>/error.txt``;
    no record is written, so the next table command tries the run again.
    """
    try:
        with run_lock(spec.run_id):
            record = find_record(spec)  # another runner may have finished it while this one waited
            if record is None:
                record = executor(spec, progress=progress)
                if record.spec.run_id != spec.run_id:
                    raise RuntimeError(f"the executor returned the record of {record.spec.run_id}, not {spec.run_id}")
                write_record(record)
                record = replace(record, correspondences=None)  # saved beside it; not sent back to the parent
        return spec.run_id, record, None
    except Exception as err:  # noqa: BLE001 - one failed run must not stop the table
        atomic_write_text(run_dir(spec) / "error.txt", traceback.format_exc())
        return spec.run_id, None, f"{type(err).__name__}: {err}"


def default_executor() -> Executor:
    from mincd_bench.bench.execute import execute

    return execute


def _summary(record: RunRecord) -> str:
    m = record.mean
    parts = [f"{k} {m[k]:.3f}" for k in ("IR", "RR@0.05", "RR@0.1") if isinstance(m.get(k), (int, float))]
    return ", ".join(parts) + f" (mean of {len(record.metrics)} scenes)"


def _duration(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.1f} s"


@dataclass
class Outcome:
    """What an execution did: records by run id, failures by run id (one-line error)."""

    records: dict[str, RunRecord] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, run_id: str, record: RunRecord | None, error: str | None, seconds: float) -> str:
        self.seconds[run_id] = seconds
        if record is not None:
            self.records[run_id] = record
            return f"done in {_duration(seconds)}: {_summary(record)}"
        self.failures[run_id] = error or "unknown error"
        return f"FAILED after {_duration(seconds)}: {error} (traceback: {run_dir_of(run_id) / 'error.txt'})"


def run_dir_of(run_id: str) -> Path:
    return results_dir() / "runs" / run_id


def _execute_serial(todo, executor, console, progress, outcome: Outcome) -> None:
    from rich.markup import escape

    for k, run in enumerate(todo, start=1):
        console.rule(escape(f"[{k}/{len(todo)}] {run.describe()}"))
        start = time.perf_counter()
        run_id, record, error = run_one(executor, run.spec, progress)
        console.print(f"  {run.spec.run_id}: {outcome.add(run_id, record, error, time.perf_counter() - start)}",
                      markup=False, highlight=False)


def _execute_pool(todo, executor, jobs, console, progress, outcome: Outcome) -> None:
    """``jobs`` spawned worker processes, quiet (no Lightning banners, tips or deprecation warnings:
    :func:`mincd_bench.bench.progress.init_worker`); their steps and validation lines come back on a
    queue to one rich display here: a bar for the runs, one per run in flight with its steps."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from mincd_bench.bench.progress import PoolDisplay, init_worker, run_in_worker

    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold torch threads
    slots, events = ctx.Queue(), ctx.Queue()
    for gpu in gpu_slots(jobs, visible_gpus()):
        slots.put(gpu)
    start = time.perf_counter()
    labels = {run.spec.run_id: run.describe() for run in todo}
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=init_worker,
                             initargs=(slots, events)) as pool, \
            Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                     console=console, disable=not progress) as bar, PoolDisplay(bar, events, labels) as display:
        task = bar.add_task(f"runs ({jobs} processes)", total=len(todo))
        futures = {pool.submit(run_in_worker, executor, run.spec): run for run in todo}
        try:
            for fut in as_completed(futures):
                run = futures[fut]
                try:
                    run_id, record, error = fut.result()
                except Exception as err:  # noqa: BLE001 - a worker died (killed, out of memory)
                    run_id, record, error = run.spec.run_id, None, f"{type(err).__name__}: {err}"
                display.finished(run.spec.run_id)
                bar.console.print(f"  {run.describe()}: {outcome.add(run_id, record, error, time.perf_counter() - start)}",
                                  markup=False, highlight=False, soft_wrap=True)
                bar.advance(task)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def submitit_folder() -> Path:
    return results_dir() / "runs" / ".submitit" / "%j"


def _execute_submitit(todo, executor, jobs, cluster, console, progress, outcome: Outcome, slurm: SlurmOptions) -> None:
    import submitit
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    folder = submitit_folder()
    ex = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
    ex.update_parameters(**submitit_parameters(cluster, jobs, slurm))
    specs = [run.spec for run in todo]
    jobs_ = ex.map_array(run_one, [executor] * len(specs), specs, [False] * len(specs))
    console.print(f"submitted {len(jobs_)} {cluster} jobs (logs: {folder.parent})")
    start = time.perf_counter()
    pending = dict(zip(range(len(jobs_)), jobs_))
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, disable=not progress) as bar:
        task = bar.add_task(f"{cluster} jobs", total=len(jobs_))
        while pending:
            for i in [i for i, job in pending.items() if job.done()]:
                job = pending.pop(i)
                try:
                    run_id, record, error = job.results()[0]  # task 0 = rank 0 of a multi-GPU job
                except Exception as err:  # noqa: BLE001 - the job itself failed (timeout, node failure)
                    run_id, record, error = specs[i].run_id, None, f"{type(err).__name__}: {str(err).splitlines()[0]}"
                bar.console.print(f"  {todo[i].describe()}: {outcome.add(run_id, record, error, time.perf_counter() - start)}",
                                  markup=False, highlight=False, soft_wrap=True)
                bar.advance(task)
            if pending:
                time.sleep(float(slurm.poll_s))


def execute_runs(todo: list[PlannedRun], executor: Executor | None = None, jobs: int = 1, launcher: str = "local",
                 console=None, progress: bool = True, slurm: SlurmOptions | None = None,
                 data_step: Callable[..., None] | None = None) -> Outcome:
    """Executes the ``todo`` runs (distinct run ids); returns their records and failures.

    First, here, ``data_step(specs, progress)`` renders and prepares the synthetic data all of them
    read (announced), so local workers never render the same data side by side; by default the
    executor's own ``data_step`` attribute (the default executor's: ``execute.ensure_run_data``),
    none for an executor without one."""
    from rich.console import Console

    if launcher not in LAUNCHERS:
        raise InputError(f"--launcher {launcher}", f"expected one of {', '.join(LAUNCHERS)}")
    if jobs < 1:
        raise InputError(f"--jobs {jobs}", "expected at least 1")
    console = console or Console()
    executor = executor or default_executor()
    data_step = data_step or getattr(executor, "data_step", None)
    outcome = Outcome()
    if not todo:
        return outcome
    if data_step is not None and launcher == "local":  # a cluster job renders where it runs (one at a time)
        data_step([run.spec for run in todo], progress)
    if launcher == "local" and jobs == 1:
        _execute_serial(todo, executor, console, progress, outcome)
    elif launcher == "local":
        _execute_pool(todo, executor, jobs, console, progress, outcome)
    else:
        _execute_submitit(todo, executor, jobs, "slurm" if launcher == "slurm" else "local", console, progress,
                          outcome, slurm or SlurmOptions())
    return outcome


@dataclass
class Report:
    """What a table command planned, ran and wrote."""

    plans: list[TablePlan]
    outcome: Outcome
    reused: set[str]
    outputs: dict[int, list[Path]] = field(default_factory=dict)
    dry_run: bool = False
    wall_s: float = 0.0

    @property
    def exit_code(self) -> int:
        return 1 if self.outcome.failures else 0

    def summary(self) -> list[str]:
        """One line per table: what has a record, what ran now, what failed, what cannot run and why."""
        out = []
        for plan in self.plans:
            runs = plan.distinct()
            ids = [r.spec.run_id for r in runs if r.status != "blocked"]
            have = [i for i in ids if i in self.reused or i in self.outcome.records]
            ran = [i for i in ids if i in self.outcome.records]
            failed = [i for i in ids if i in self.outcome.failures]
            todo = [i for i in ids if i not in have and i not in failed]
            blocked = Counter(r.reason for r in runs if r.status == "blocked")
            parts = [f"{len(have)}/{len(runs)} runs have records" + ("" if self.dry_run else f" ({len(ran)} run now)")]
            if todo:
                parts.append(f"{len(todo)} would run" if self.dry_run else f"{len(todo)} not run yet")
            if failed:
                parts.append(f"{len(failed)} failed")
            line = f"table {plan.table.number}: " + ", ".join(parts)
            if blocked:
                line += f"; cannot run {sum(blocked.values())}: " + "; ".join(
                    f"{reason} ({n})" for reason, n in blocked.items())
            out.append(line)
        return out

    def timing(self) -> str | None:
        """Wall time of the runs executed now and the sum of their records' timings (train, test...)."""
        if not self.outcome.seconds:
            return None
        sums: dict[str, float] = {}
        for record in self.outcome.records.values():
            reused = record.timings.get("training_reused", 0.0) == 1.0  # its train_s was spent by another run
            for k, v in record.timings.items():
                if k.endswith("_s") and isinstance(v, (int, float)) and not (reused and k in ("train_s", "prepare_s")):
                    sums[k] = sums.get(k, 0.0) + float(v)
        parts = ", ".join(f"{k} {_duration(v)}" for k, v in sorted(sums.items()))
        return (f"executed {len(self.outcome.seconds)} runs in {_duration(self.wall_s)} wall"
                + (f"; records' timings summed: {parts}" if parts else ""))


def print_plan(plans: list[TablePlan], env: Environment, console) -> None:
    """The dry-run listing: per table, each run that exists, would execute, or cannot run and why."""
    from rich.markup import escape

    labels = {"done": "[green]exists     [/]", "todo": "[yellow]would run  [/]", "blocked": "[red]cannot run [/]"}
    datasets = [d for d in DATASETS if any(d in p.table.datasets() for p in plans)]
    console.print(f"plan · profile {env.profile} · seeds {', '.join(map(str, env.seeds))} · results "
                  f"{results_dir()}", soft_wrap=True, markup=False)
    for d in datasets:
        console.print(f"  data · {env.sources.describe(d)}", soft_wrap=True, markup=False)
    for plan in plans:
        t = plan.table
        console.print(f"[bold]table {t.number}[/] ({t.label}): {escape(t.title)}", soft_wrap=True)
        for run in plan.distinct():
            tail = f"  -> {escape(run.reason)}" if run.status == "blocked" else f"  ({run.spec.run_id})"
            console.print(f"  {labels[run.status]} {escape(run.describe())}{tail}", soft_wrap=True)


def data_plan(specs) -> list[str]:
    """The dry run's data lines: for each synthetic stand-in the runs read, what a real run would
    render and prepare first, where, and about how long (``registry.DataPlan.describe``)."""
    from mincd_bench.bench.execute import data_needs
    from mincd_bench.data.registry import plan_synthetic

    return [f"data first · {plan_synthetic(name, need).describe()}" for name, need in data_needs(specs).items()]


def run_tables(tables: list[TableSpec], env: Environment, jobs: int = 1, launcher: str = "local",
               dry_run: bool = False, executor: Executor | None = None, console=None, progress: bool = True,
               slurm: SlurmOptions | None = None, out_dir: Path | None = None, render: bool = True) -> Report:
    """Plans, executes what is missing (each distinct run once) and renders every table.

    Returns the :class:`Report`; tables go to ``out_dir`` (default ``results/tables``).
    """
    from rich.console import Console

    from mincd_bench.config import load_config

    console = console or Console()
    if launcher not in LAUNCHERS:
        raise InputError(f"--launcher {launcher}", f"expected one of {', '.join(LAUNCHERS)}")
    load_config(env.profile)  # a bad profile is the user's error, not a blocked run
    plans = [plan_table(t, env) for t in tables]
    runs = {r.spec.run_id: r for p in plans for r in p.runs.values() if r.status != "blocked"}
    reused = {i for i, r in runs.items() if r.status == "done"}
    todo = [r for r in runs.values() if r.status == "todo"]
    if dry_run:
        print_plan(plans, env, console)
        for line in data_plan([run.spec for run in todo]):
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        where = (describe_local(jobs, visible_gpus()) if launcher == "local" else
                 describe_submitit("slurm" if launcher == "slurm" else "local", len(todo), jobs,
                                   slurm or SlurmOptions(), submitit_folder()))
        for line in where:
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        return Report(plans, Outcome(), reused, dry_run=True)
    console.print(f"{len(runs)} distinct runs: {len(reused)} have records (reused), {len(todo)} to execute")
    start = time.perf_counter()
    outcome = execute_runs(todo, executor, jobs, launcher, console, progress, slurm)
    report = Report(plans, outcome, reused, wall_s=time.perf_counter() - start)
    from mincd_bench.methods.trainer_settings import is_rank_zero

    if render and is_rank_zero():  # a rank > 0 of a DDP run in this process computes, never writes
        from mincd_bench.bench.tables import render_and_write

        records = dict(outcome.records)
        for run_id in reused:
            record = find_record(runs[run_id].spec)
            if record is not None:
                records[run_id] = record
        for plan in plans:
            report.outputs[plan.table.number] = render_and_write(plan, records, outcome.failures, env, console,
                                                                 out_dir=out_dir)
    return report
