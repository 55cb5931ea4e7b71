"""Executes the runs a table still needs, one of three ways: the launchers.

- ``local``, ``jobs == 1``: one after another in this process (:func:`_execute_serial`);
- ``local``, ``jobs > 1``: independent runs in parallel spawned processes, each pinned to one GPU
  when there are GPUs (:func:`_execute_pool`; the executor must be importable by name);
- ``slurm``: a submitit job array; ``submitit-local``: submitit's local executor, for trying the
  same path without a cluster (:func:`_execute_submitit`).

Every run goes through :func:`run_one`, which makes it with
:func:`~mincd_bench.bench.running.execute.run_and_write` (the path ``mincd-bench run`` takes too)
and keeps a failure's traceback. The executor is injected: ``executor(spec, progress=bool) ->
RunRecord`` (default :func:`mincd_bench.bench.running.execute.execute`); it must not write the
record. Where runs go is planned in :mod:`mincd_bench.bench.running.placement`.
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path

from mincd_bench.bench.reporting.plan import PlannedRun
from mincd_bench.bench.reporting.records import (
    RunRecord,
    RunSpec,
    atomic_write_text,
    results_dir,
    run_dir,
)
from mincd_bench.bench.running.execute import Executor, execute, run_and_write
from mincd_bench.bench.running.placement import (
    SlurmOptions,
    gpu_slots,
    submitit_parameters,
    visible_gpus,
)
from mincd_bench.bench.running.progress import reporter
from mincd_bench.errors import InputError

LAUNCHERS = ("local", "slurm", "submitit-local")


def _summary(record: RunRecord) -> str:
    m = record.mean
    parts = [
        f"{k} {m[k]:.3f}" for k in ("IR", "RR@0.05", "RR@0.1") if isinstance(m.get(k), (int, float))
    ]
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
        return (
            f"FAILED after {_duration(seconds)}: {error} (traceback: "
            f"{run_dir_of(run_id) / 'error.txt'})"
        )


def run_dir_of(run_id: str) -> Path:
    return results_dir() / "runs" / run_id


def run_one(
    executor: Executor, spec: RunSpec, progress: bool = False
) -> tuple[str, RunRecord | None, str | None]:
    """One run of a table through :func:`~mincd_bench.bench.running.execute.run_and_write` (reused,
    or
    executed and written); ``(run_id, record, None)`` or ``(run_id, None, error)``.

    An exception is caught (the other runs go on) and its traceback kept in ``runs/<id>/error.txt``;
    no record is written, so the next table command tries the run again. The record comes back
    without its correspondences (saved beside it; not sent back to the parent process).
    """
    try:
        record = run_and_write(spec, executor, progress=progress).record
        return spec.run_id, replace(record, correspondences=None), None
    except Exception as err:  # noqa: BLE001 - one failed run must not stop the table
        atomic_write_text(run_dir(spec) / "error.txt", traceback.format_exc())
        return spec.run_id, None, f"{type(err).__name__}: {err}"


def run_in_worker(executor: Executor, spec: RunSpec) -> tuple[str, RunRecord | None, str | None]:
    """What a pool worker runs: :func:`run_one`, with the worker's reporter
    (:mod:`mincd_bench.bench.running.progress`) naming ``spec``'s run."""
    target = reporter()
    if target is not None:
        target.run_id = spec.run_id
    return run_one(executor, spec, False)


def _execute_serial(todo, executor, console, progress, outcome: Outcome) -> None:
    from rich.markup import escape

    for k, run in enumerate(todo, start=1):
        console.rule(escape(f"[{k}/{len(todo)}] {run.describe()}"))
        start = time.perf_counter()
        run_id, record, error = run_one(executor, run.spec, progress)
        console.print(
            f"  {run.spec.run_id}: "
            f"{outcome.add(run_id, record, error, time.perf_counter() - start)}",
            markup=False,
            highlight=False,
        )


def _execute_pool(todo, executor, jobs, console, progress, outcome: Outcome) -> None:
    """``jobs`` spawned worker processes, quiet (no Lightning banners, tips or deprecation warnings:
    :func:`mincd_bench.bench.running.progress.init_worker`); their steps and validation lines come
    back on a queue to one rich display here: a bar for the runs, one per run in flight with its
    steps."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from mincd_bench.bench.running.progress import PoolDisplay, init_worker

    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold torch threads
    slots, events = ctx.Queue(), ctx.Queue()
    for gpu in gpu_slots(jobs, visible_gpus()):
        slots.put(gpu)
    start = time.perf_counter()
    labels = {run.spec.run_id: run.describe() for run in todo}
    with (
        ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=init_worker, initargs=(slots, events)
        ) as pool,
        Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            disable=not progress,
        ) as bar,
        PoolDisplay(bar, events, labels) as display,
    ):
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
                bar.console.print(
                    f"  {run.describe()}: "
                    f"{outcome.add(run_id, record, error, time.perf_counter() - start)}",
                    markup=False,
                    highlight=False,
                    soft_wrap=True,
                )
                bar.advance(task)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def submitit_folder() -> Path:
    return results_dir() / "runs" / ".submitit" / "%j"


def _execute_submitit(
    todo, executor, jobs, cluster, console, progress, outcome: Outcome, slurm: SlurmOptions
) -> None:
    import submitit
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    folder = submitit_folder()
    ex = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
    ex.update_parameters(**submitit_parameters(cluster, jobs, slurm))
    specs = [run.spec for run in todo]
    jobs_ = ex.map_array(run_one, [executor] * len(specs), specs, [False] * len(specs))
    console.print(f"submitted {len(jobs_)} {cluster} jobs (logs: {folder.parent})")
    start = time.perf_counter()
    pending = dict(zip(range(len(jobs_)), jobs_, strict=False))
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not progress,
    ) as bar:
        task = bar.add_task(f"{cluster} jobs", total=len(jobs_))
        while pending:
            for i in [i for i, job in pending.items() if job.done()]:
                job = pending.pop(i)
                try:
                    run_id, record, error = job.results()[0]  # task 0 = rank 0 of a multi-GPU job
                except Exception as err:  # noqa: BLE001 - the job itself failed (timeout, node failure)
                    run_id, record, error = (
                        specs[i].run_id,
                        None,
                        f"{type(err).__name__}: {str(err).splitlines()[0]}",
                    )
                bar.console.print(
                    f"  {todo[i].describe()}: "
                    f"{outcome.add(run_id, record, error, time.perf_counter() - start)}",
                    markup=False,
                    highlight=False,
                    soft_wrap=True,
                )
                bar.advance(task)
            if pending:
                time.sleep(float(slurm.poll_s))


def execute_runs(
    todo: list[PlannedRun],
    executor: Executor | None = None,
    jobs: int = 1,
    launcher: str = "local",
    console=None,
    progress: bool = True,
    slurm: SlurmOptions | None = None,
    data_step: Callable[..., None] | None = None,
) -> Outcome:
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
    executor = executor or execute
    data_step = data_step or getattr(executor, "data_step", None)
    outcome = Outcome()
    if not todo:
        return outcome
    if (
        data_step is not None and launcher == "local"
    ):  # a cluster job renders where it runs (one at a time)
        data_step([run.spec for run in todo], progress)
    if launcher == "local" and jobs == 1:
        _execute_serial(todo, executor, console, progress, outcome)
    elif launcher == "local":
        _execute_pool(todo, executor, jobs, console, progress, outcome)
    else:
        _execute_submitit(
            todo,
            executor,
            jobs,
            "slurm" if launcher == "slurm" else "local",
            console,
            progress,
            outcome,
            slurm or SlurmOptions(),
        )
    return outcome
