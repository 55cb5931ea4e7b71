"""A table command: plans the runs of paper tables, executes the missing ones, renders the tables.

:func:`run_tables` plans (:mod:`mincd_bench.bench.reporting.plan`: every finished run is reused, a
run that cannot be made here is blocked with the reason the table prints), executes what is missing,
each distinct run once, with one of the launchers (:mod:`mincd_bench.bench.running.launchers`), and
renders every table from the records (:mod:`mincd_bench.bench.reporting.tables`). Records are
written atomically when a run finishes, so a killed table resumes where it stopped and never redoes
a finished run. The dry run prints the plan, the data each run would render first and where the runs
would go (:mod:`mincd_bench.bench.running.placement`).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

from mincd_bench.bench.reporting.estimates import Estimates
from mincd_bench.bench.reporting.plan import Environment, TablePlan, plan_table
from mincd_bench.bench.reporting.records import all_records, find_record, results_dir
from mincd_bench.bench.reporting.specs import DATASETS, TableSpec
from mincd_bench.bench.reporting.tables import render_and_write
from mincd_bench.bench.running.execute import Executor, data_needs
from mincd_bench.bench.running.launchers import (
    LAUNCHERS,
    Outcome,
    _duration,
    execute_runs,
    submitit_folder,
)
from mincd_bench.bench.running.placement import (
    SlurmOptions,
    describe_local,
    describe_submitit,
    visible_gpus,
)
from mincd_bench.config import load_config
from mincd_bench.errors import InputError, require_extra
from mincd_bench.rank import is_rank_zero


@dataclass
class Report:
    """What a table command planned, ran and wrote."""

    plans: list[TablePlan]
    outcome: Outcome
    reused: set[str]
    outputs: dict[int, list[Path]] = field(default_factory=dict)
    dry_run: bool = False
    wall_s: float = 0.0
    estimates: Estimates | None = None  # a dry run's: from the records of this results root

    @property
    def exit_code(self) -> int:
        return 1 if self.outcome.failures else 0

    def summary(self) -> list[str]:
        """One line per table: what has a record, what ran now, what failed, what cannot run and
        why."""
        out = []
        for plan in self.plans:
            runs = plan.distinct()
            ids = [r.spec.run_id for r in runs if r.status != "blocked"]
            have = [i for i in ids if i in self.reused or i in self.outcome.records]
            ran = [i for i in ids if i in self.outcome.records]
            failed = [i for i in ids if i in self.outcome.failures]
            todo = [i for i in ids if i not in have and i not in failed]
            blocked = Counter(r.reason for r in runs if r.status == "blocked")
            parts = [
                f"{len(have)}/{len(runs)} runs have records"
                + ("" if self.dry_run else f" ({len(ran)} run now)")
            ]
            if todo:
                parts.append(
                    f"{len(todo)} would run" if self.dry_run else f"{len(todo)} not run yet"
                )
                if self.estimates is not None:
                    parts[-1] += " " + _estimated(
                        self.estimates, [r.spec for r in runs if r.spec.run_id in todo]
                    )
            if failed:
                parts.append(f"{len(failed)} failed")
            line = f"table {plan.table.number}: " + ", ".join(parts)
            if blocked:
                line += f"; cannot run {sum(blocked.values())}: " + "; ".join(
                    f"{reason} ({n})" for reason, n in blocked.items()
                )
            out.append(line)
        return out

    def timing(self) -> str | None:
        """Wall time of the runs executed now and the sum of their records' timings (train,
        test...)."""
        if not self.outcome.seconds:
            return None
        sums: dict[str, float] = {}
        for record in self.outcome.records.values():
            for k, v in asdict(
                record.timings
            ).items():  # a reused training's seconds were spent by another run
                if v is not None and not (record.training_reused and k in ("train_s", "prepare_s")):
                    sums[k] = sums.get(k, 0.0) + float(v)
        parts = ", ".join(f"{k} {_duration(v)}" for k, v in sorted(sums.items()))
        return f"executed {len(self.outcome.seconds)} runs in {_duration(self.wall_s)} wall" + (
            f"; records' timings summed: {parts}" if parts else ""
        )


def _estimated(estimates: Estimates, specs: list) -> str:
    seconds, unknown = estimates.total(specs)
    known = len(specs) - unknown
    text = (
        f"(about {seconds / 3600:.1f} h here for {known}, from the timings of this results "
        "root's records of the same method and profile"
        if known
        else "(no estimate: this results root holds no record of the same method and profile"
    )
    return text + (f"; {unknown} without one)" if known and unknown else ")")


def print_plan(
    plans: list[TablePlan], env: Environment, console, estimates: Estimates | None = None
) -> None:
    """The dry-run listing: per table, each run that exists, would execute (with its estimate,
    where ``estimates`` has one), or cannot run and why."""
    from rich.markup import escape

    labels = {
        "done": "[green]exists     [/]",
        "todo": "[yellow]would run  [/]",
        "blocked": "[red]cannot run [/]",
    }
    datasets = [d for d in DATASETS if any(d in p.table.datasets() for p in plans)]
    console.print(
        f"plan · profile {env.profile} · seeds {', '.join(map(str, env.seeds))} · results "
        f"{results_dir()}",
        soft_wrap=True,
        markup=False,
    )
    for d in datasets:
        console.print(f"  data · {env.sources.describe(d)}", soft_wrap=True, markup=False)
    for plan in plans:
        t = plan.table
        console.print(f"[bold]table {t.number}[/] ({t.label}): {escape(t.title)}", soft_wrap=True)
        for run in plan.distinct():
            tail = (
                f"  -> {escape(run.reason)}"
                if run.status == "blocked"
                else f"  ({run.spec.run_id})"
            )
            seconds = estimates.seconds_of(run.spec) if estimates and run.status == "todo" else None
            if seconds is not None:
                tail += f" ~{seconds / 60:.0f} min"
            console.print(f"  {labels[run.status]} {escape(run.describe())}{tail}", soft_wrap=True)


def data_plan(specs) -> list[str]:
    """The dry run's data lines: for each synthetic stand-in the runs read, what a real run would
    render and prepare first, where, and about how long (``render_plan.DataPlan.describe``)."""
    from mincd_bench.data.render_plan import plan_synthetic

    return [
        f"data first · {plan_synthetic(name, need).describe()}"
        for name, need in data_needs(specs).items()
    ]


def run_tables(
    tables: list[TableSpec],
    env: Environment,
    jobs: int = 1,
    launcher: str = "local",
    dry_run: bool = False,
    executor: Executor | None = None,
    console=None,
    progress: bool = True,
    slurm: SlurmOptions | None = None,
    out_dir: Path | None = None,
    render: bool = True,
) -> Report:
    """Plans, executes what is missing (each distinct run once) and renders every table.

    Returns the :class:`Report`; tables go to ``out_dir`` (default ``results/tables``).
    """
    from rich.console import Console

    console = console or Console()
    if launcher not in LAUNCHERS:
        raise InputError(f"--launcher {launcher}", f"expected one of {', '.join(LAUNCHERS)}")
    if launcher != "local" and not dry_run:
        require_extra("submitit", "slurm", f"--launcher {launcher}")
    load_config(env.profile)  # a bad profile is the user's error, not a blocked run
    plans = [plan_table(t, env) for t in tables]
    runs = {r.spec.run_id: r for p in plans for r in p.runs.values() if r.status != "blocked"}
    reused = {i for i, r in runs.items() if r.status == "done"}
    todo = [r for r in runs.values() if r.status == "todo"]
    if dry_run:
        estimates = Estimates.of(all_records())
        print_plan(plans, env, console, estimates)
        for line in data_plan([run.spec for run in todo]):
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        where = (
            describe_local(jobs, visible_gpus())
            if launcher == "local"
            else describe_submitit(
                "slurm" if launcher == "slurm" else "local",
                len(todo),
                jobs,
                slurm or SlurmOptions(),
                submitit_folder(),
            )
        )
        for line in where:
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        return Report(plans, Outcome(), reused, dry_run=True, estimates=estimates)
    console.print(
        f"{len(runs)} distinct runs: {len(reused)} have records (reused), {len(todo)} to execute"
    )
    start = time.perf_counter()
    outcome = execute_runs(todo, executor, jobs, launcher, console, progress, slurm)
    report = Report(plans, outcome, reused, wall_s=time.perf_counter() - start)
    if render and is_rank_zero():  # a rank > 0 of a DDP run in this process computes, never writes
        records = dict(outcome.records)
        for run_id in reused:
            record = find_record(runs[run_id].spec)
            if record is not None:
                records[run_id] = record
        for plan in plans:
            report.outputs[plan.table.number] = render_and_write(
                plan, records, outcome.failures, env, console, out_dir=out_dir
            )
    return report
