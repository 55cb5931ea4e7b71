"""`mincd-bench run` (train + test one method) and `mincd-bench eval` (oracle or a checkpoint)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from mincd_bench.commands import (ACCELERATOR, DEVICES, LOGGER, NUM_NODES, PRECISION, SET, STRATEGY,
                                   scene_list, trainer_options, trainer_overrides)
from mincd_bench.errors import InputError


def print_record(record) -> None:
    from rich.console import Console
    from rich.table import Table

    metrics = ["IR", "FMR", "PIR", "RR@0.05", "RR@0.1", "RRE", "RTE", "pairs"]
    metrics += sorted(k for k in record.mean if k not in metrics)  # a variant's own (e.g. key_precision)
    table = Table(title=f"{record.spec.method} | train {'+'.join(record.spec.train) or '-'} | "
                        f"{record.data.get('name', record.spec.data)} | profile {record.spec.profile}")
    table.add_column("scene")
    for m in metrics:
        table.add_column(m, justify="right")

    def fmt(key, value):
        if value is None or value != value:
            return "-"
        if key == "pairs":
            return f"{int(value)}"
        if key in ("RRE",):
            return f"{value:.2f}"
        if key in ("RTE",):
            return f"{value:.3f}"
        if key in ("IR", "FMR", "PIR") or key.startswith("RR@"):
            return f"{100 * value:.1f}"
        return f"{value:.3g}"

    for scene, vals in record.metrics.items():
        table.add_row(scene, *[fmt(m, vals.get(m)) for m in metrics])
    table.add_row("[bold]mean[/bold]", *[fmt(m, record.mean.get(m)) for m in metrics])
    Console().print(table)
    Console().print("IR/FMR/PIR/RR in %, RRE in deg, RTE in m; mean = mean of scene means.")


def run_spec(spec, force: bool = False, progress: bool = True, resume: bool = True):
    """Reuses the spec's record if it exists (unless ``force``, which also drops its checkpoints),
    else executes it (continuing from its last checkpoint when ``resume``) and writes the record;
    all under the run's lock. Prints the record's path and the checkpoint's (learned methods).
    Under DDP every rank runs this (Lightning re-runs the command); rank 0 alone deletes, writes
    and prints (a later rank starts while rank 0 trains: its ``--force`` must not delete)."""
    import shutil

    from mincd_bench.bench.execute import execute
    from mincd_bench.bench.lock import run_lock
    from mincd_bench.bench.records import (find_record, record_path, run_dir, training_dir, writable_results_dir,
                                           write_record)
    from mincd_bench.methods.trainer_settings import is_rank_zero, wandb_sync_hint

    writable_results_dir()
    with run_lock(spec.run_id):  # another process running the same spec: wait, then reuse its record
        if force and is_rank_zero():
            shutil.rmtree(run_dir(spec), ignore_errors=True)
            shutil.rmtree(training_dir(spec), ignore_errors=True)
        existing = find_record(spec)
        if existing is not None:
            typer.echo(f"reusing {record_path(spec)} (use --force to run again)")
            record = existing
        else:
            record = execute(spec, progress=progress, resume=resume)
            path = write_record(record)
            if is_rank_zero():
                typer.echo(f"record: {path}")
                hint = wandb_sync_hint(training_dir(spec))
                if hint:
                    typer.echo(f"wandb logged offline; to upload: {hint}")
    if record.checkpoint and is_rank_zero():
        typer.echo(f"checkpoint: {record.checkpoint} (mincd-bench eval --checkpoint PATH tests it elsewhere)")
    return record


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("run")
    def run(
        method: str = typer.Option(..., help="matr | diffpnp | bpnp | mincd | oracle"),
        train: str = typer.Option(..., help="train scenes, comma-separated (e.g. office), or all"),
        test: str = typer.Option("all", help="test scenes, comma-separated, or all"),
        data: str = typer.Option("synthetic", help="synthetic | a stand-in name | a prepared dataset path"),
        profile: str = typer.Option("cpu", help="smoke | cpu | paper | a YAML path"),
        seed: int = typer.Option(0, min=0),
        epochs: Optional[int] = typer.Option(None, min=1, help="override train.epochs"),
        set_: list[str] = SET,
        force: bool = typer.Option(False, help="run again from scratch even if a record or checkpoint exists"),
        resume: bool = typer.Option(True, help="continue an interrupted run from its last checkpoint"),
        accelerator: Optional[str] = ACCELERATOR, devices: Optional[str] = DEVICES,
        num_nodes: Optional[int] = NUM_NODES, strategy: Optional[str] = STRATEGY,
        precision: Optional[str] = PRECISION, logger: list[str] = LOGGER,
    ):
        """Train METHOD on the train scenes, test on every test scene, write a run record."""
        from mincd_bench.bench.records import RunSpec
        from mincd_bench.config import load_config
        from mincd_bench.methods.trainer_settings import check_placement, is_rank_zero, settings

        overrides = list(set_) + ([f"train.epochs={epochs}"] if epochs is not None else [])
        overrides += trainer_overrides(trainer_options(accelerator, devices, num_nodes, strategy, precision, logger))
        check_placement(settings(load_config(profile, overrides).get("trainer")))  # fail fast on a bad option
        scenes = scene_list(train, "--train")
        spec = RunSpec(method=method, train=tuple(scenes or ()), test=tuple(scene_list(test, "--test") or ()), data=data, profile=profile,
                       seed=seed, overrides=tuple(overrides))
        record = run_spec(spec, force, resume=resume)
        if is_rank_zero():
            print_record(record)

    @app.command("eval")
    def eval_(
        method: str = typer.Option("oracle", help="oracle (learned methods: use --checkpoint)"),
        checkpoint: Optional[Path] = typer.Option(None, help="a Lightning checkpoint of a learned method, or a "
                                                  "trunk (results/trunk/matr-cpu.pt: MATR of --profile, not fine-tuned)"),
        data: str = typer.Option("synthetic"),
        test: str = typer.Option("all", help="test scenes, comma-separated, or all"),
        profile: str = typer.Option("cpu"),
        seed: int = typer.Option(0, min=0),
        noise_px: float = typer.Option(0.0, min=0.0, help="oracle: Gaussian pixel noise sigma"),
        outliers: float = typer.Option(0.0, min=0.0, max=1.0, help="oracle: share of correspondences replaced by random pixels"),
        set_: list[str] = SET,
        force: bool = typer.Option(False),
        accelerator: Optional[str] = ACCELERATOR, devices: Optional[str] = DEVICES,
        num_nodes: Optional[int] = NUM_NODES, strategy: Optional[str] = STRATEGY,
        precision: Optional[str] = PRECISION,
    ):
        """Evaluate the oracle, or test a trained checkpoint, on the test scenes; writes a run record
        (a checkpoint is tested with the Trainer options and --profile's trainer section, not those it
        trained with)."""
        from mincd_bench.bench.records import RunSpec
        from mincd_bench.config import load_config
        from mincd_bench.methods.trainer_settings import check_placement, is_rank_zero, settings

        given = trainer_options(accelerator, devices, num_nodes, strategy, precision)
        if checkpoint is not None:
            from mincd_bench.methods.train import evaluate_checkpoint

            from mincd_bench.bench.records import writable_results_dir, write_record

            if not checkpoint.is_file():
                raise InputError(checkpoint, "expected a checkpoint file (.ckpt)")
            writable_results_dir()
            section = settings({**(load_config(profile).get("trainer") or {}), **given})
            check_placement(section)
            record = evaluate_checkpoint(checkpoint, data=data, test_scenes=tuple(scene_list(test, "--test") or ()),
                                         overrides=list(set_), trainer=section, profile=profile)
            path = write_record(record)
            if is_rank_zero():
                typer.echo(f"record: {path}")
                print_record(record)
            return
        if given:
            raise InputError("--accelerator/--devices/--num-nodes/--strategy/--precision",
                             "expected them only with --checkpoint (the oracle runs no Trainer)")
        if method != "oracle":
            raise InputError(f"--method {method}", "expected oracle, or pass --checkpoint for a learned method")
        overrides = list(set_) + [f"oracle.noise_px={noise_px}", f"oracle.outliers={outliers}"]
        spec = RunSpec(method="oracle", train=(), test=tuple(scene_list(test, "--test") or ()), data=data, profile=profile, seed=seed,
                       overrides=tuple(overrides))
        print_record(run_spec(spec, force))
