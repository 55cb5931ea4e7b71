"""`mincd-bench table N|all` (plan, run what is missing, render) and `mincd-bench leaderboard`."""

from __future__ import annotations

from pathlib import Path

import typer

from mincd_bench.commands import (
    ACCELERATOR,
    DEVICES,
    LOGGER,
    NUM_NODES,
    PRECISION,
    STRATEGY,
    trainer_options,
    trainer_overrides,
)
from mincd_bench.errors import InputError


def data_sources(data: str, rgbdv2: str | None, scannet: str | None, realsense: str | None):
    """CLI data options -> :class:`~mincd_bench.bench.reporting.specs.DataSources` (paths must
    exist)."""
    from mincd_bench.bench.reporting.specs import DataSources

    paths = {"rgbdv2": rgbdv2, "scannet": scannet, "realsense": realsense}
    if data != "synthetic":
        paths["7scenes"] = data
    from mincd_bench.data.prepared import is_prepared

    for key, path in paths.items():
        if path and not is_prepared(Path(path).expanduser()):
            flag = "--data" if key == "7scenes" else f"--data-{key}"
            found = "nothing" if not Path(path).expanduser().exists() else "no metadata/*.pkl"
            raise InputError(
                f"{flag} {path}",
                f"expected `synthetic` or an existing prepared dataset folder "
                f"(`mincd-bench data prepare` writes one), found {found}",
            )
    given = tuple((k, str(Path(v).expanduser().resolve())) for k, v in paths.items() if v)
    return DataSources("synthetic" if data == "synthetic" else dict(given)["7scenes"], given)


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("table")
    def table(
        which: str = typer.Argument(..., help="table number 1..8, or all"),
        data: str = typer.Option(
            "synthetic", help="synthetic (the stand-ins) | a prepared 7-Scenes path"
        ),
        data_rgbdv2: str | None = typer.Option(
            None, "--data-rgbdv2", help="a prepared RGB-D Scenes V2 path"
        ),
        data_scannet: str | None = typer.Option(
            None, "--data-scannet", help="a prepared ScanNet path"
        ),
        data_realsense: str | None = typer.Option(
            None, "--data-realsense", help="a prepared self-collected (RealSense) path"
        ),
        profile: str = typer.Option("cpu", help="smoke | cpu | paper | a YAML path"),
        seeds: int = typer.Option(1, min=1, help="seeds 0..K-1 per run (mean ± std in the table)"),
        jobs: int = typer.Option(
            1,
            min=1,
            help="runs in parallel (local processes, one GPU each when there are "
            "GPUs; or the cluster array width)",
        ),
        launcher: str = typer.Option("local", help="local | slurm (submitit) | submitit-local"),
        dry_run: bool = typer.Option(
            False,
            "--dry-run",
            help="print the plan: what exists, would run, cannot run, "
            "and where (GPUs per job, the submitit parameters)",
        ),
        gpus_per_job: int = typer.Option(
            1, "--gpus-per-job", min=1, help="slurm: GPUs per job (one DDP rank each)"
        ),
        slurm_partition: str | None = typer.Option(None, help="slurm partition"),
        slurm_account: str | None = typer.Option(None, help="slurm account"),
        slurm_cpus: int = typer.Option(8, min=1, help="slurm CPUs per task"),
        slurm_timeout_min: int = typer.Option(
            24 * 60, min=1, help="slurm time limit per job (minutes)"
        ),
        accelerator: str | None = ACCELERATOR,
        devices: str | None = DEVICES,
        num_nodes: int | None = NUM_NODES,
        strategy: str | None = STRATEGY,
        precision: str | None = PRECISION,
        logger: list[str] = LOGGER,
    ):
        """Regenerate a paper table: plan its runs, reuse finished ones, run the rest, render it."""
        from rich.console import Console

        from mincd_bench.bench.reporting.plan import Environment
        from mincd_bench.bench.reporting.records import writable_results_dir
        from mincd_bench.bench.reporting.specs import load_tables
        from mincd_bench.bench.runner import run_tables
        from mincd_bench.bench.running.placement import SlurmOptions
        from mincd_bench.bench.running.trainer_settings import check_placement, settings
        from mincd_bench.config import load_config

        overrides = tuple(
            trainer_overrides(
                trainer_options(accelerator, devices, num_nodes, strategy, precision, logger)
            )
        )
        trainer = settings(load_config(profile, overrides).trainer)  # a bad option fails here, once
        if launcher == "local":  # a cluster job's placement is checked where it runs
            check_placement(trainer)
        if not dry_run:
            writable_results_dir()
        env = Environment(
            data_sources(data, data_rgbdv2, data_scannet, data_realsense),
            profile,
            tuple(range(seeds)),
            overrides,
        )
        slurm = SlurmOptions(
            partition=slurm_partition,
            account=slurm_account,
            gpus_per_job=gpus_per_job,
            cpus_per_task=slurm_cpus,
            timeout_min=slurm_timeout_min,
            nodes=trainer["num_nodes"],
        )
        console = Console()
        report = run_tables(
            load_tables(which),
            env,
            jobs=jobs,
            launcher=launcher,
            dry_run=dry_run,
            console=console,
            slurm=slurm,
        )
        console.rule("what each table could and could not run" + (" (dry run)" if dry_run else ""))
        for line in report.summary() + ([report.timing()] if report.timing() else []):
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        if report.exit_code:
            raise SystemExit(
                report.exit_code
            )  # the CLI returns it (typer.Exit would be swallowed without standalone mode)

    @app.command("leaderboard")
    def leaderboard():
        """results/LEADERBOARD.md + .csv from every run record, with the oracle and the paper's
        numbers."""
        from mincd_bench.bench.reporting.leaderboard import write_leaderboard
        from mincd_bench.bench.reporting.records import writable_results_dir

        writable_results_dir()
        for path in write_leaderboard():
            typer.echo(f"wrote {path}")
