"""`mincd-bench run` (train + test one method) and `mincd-bench eval` (oracle or a checkpoint)."""

from __future__ import annotations

import os
from pathlib import Path

import typer

from mincd_bench.commands import (
    ACCELERATOR,
    DEVICES,
    LOGGER,
    NUM_NODES,
    PRECISION,
    SET,
    STRATEGY,
    scene_list,
    trainer_options,
    trainer_overrides,
)
from mincd_bench.errors import InputError
from mincd_bench.methods import check_method

PROTOCOL = ("IR", "FMR", "PIR", "RR@0.05", "RR@0.1", "RRE", "RTE", "pairs")


def _cell(key: str, value) -> str:
    if value is None or value != value:
        return "-"
    if key == "pairs":
        return f"{int(value)}"
    if key == "RRE":
        return f"{value:.2f}"
    if key == "RTE":
        return f"{value:.3f}"
    if key in ("IR", "FMR", "PIR") or key.startswith("RR@"):
        return f"{100 * value:.1f}"
    return f"{value:.3g}"


def print_record(record, console=None) -> None:
    """The record's scene and mean rows: the protocol's metrics in one table, a variant's own
    (e.g. +MinCD-Net's key_precision) in a second one, so each fits an 80-column console."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    own = sorted(k for k in record.mean if k not in PROTOCOL)
    title = (
        f"{record.spec.method} | train {record.spec.train_label} | "
        f"{record.data.get('name', record.spec.data)} | profile {record.spec.profile}"
    )
    for metrics, caption in ((PROTOCOL, title), (own, f"{record.spec.method}'s own metrics")):
        if not metrics:
            continue
        table = Table(title=caption)
        table.add_column("scene")
        for m in metrics:
            table.add_column(m, justify="right", no_wrap=True)
        for scene, vals in record.metrics.items():
            table.add_row(scene, *[_cell(m, vals.get(m)) for m in metrics])
        table.add_row("[bold]mean[/bold]", *[_cell(m, record.mean.get(m)) for m in metrics])
        console.print(table)
    console.print("IR/FMR/PIR/RR in %, RRE in deg, RTE in m; mean = mean of scene means.")


def stage2_on(profile: str, overrides: list[str]) -> list[str]:
    """``["stage2.enabled=true"]``, or ``[]`` where the profile and ``overrides`` have it on already
    (the same run, the same id, whichever way it was asked)."""
    from mincd_bench.config import load_config

    return (
        []
        if (load_config(profile, overrides).get("stage2") or {}).get("enabled")
        else ["stage2.enabled=true"]
    )


def run_spec(
    spec,
    force: bool = False,
    progress: bool = True,
    resume: bool = True,
    executor=None,
    retrain: bool = False,
):
    """Makes the spec's run through the one execute-and-write path
    (:func:`~mincd_bench.bench.running.execute.run_and_write`: its record reused unless ``force``,
    which also drops its checkpoints; else executed, continuing from its last checkpoint when
    ``resume``, and written) and says which; returns the record. ``executor``: what makes the record
    (default: :func:`~mincd_bench.bench.running.execute.execute`; ``retrain``: it trains even where
    committed stage-2 weights match). Rank 0 alone prints where it wrote."""
    from functools import partial

    from mincd_bench.bench.reporting.records import record_path, training_dir, writable_results_dir
    from mincd_bench.bench.running.execute import execute, run_and_write
    from mincd_bench.bench.running.trainer_settings import wandb_sync_hint
    from mincd_bench.rank import is_rank_zero

    writable_results_dir()
    written = run_and_write(
        spec,
        executor or partial(execute, resume=resume, retrain=retrain),
        force=force,
        progress=progress,
    )
    if written.reused:
        typer.echo(f"reusing {record_path(spec)} (use --force to run again)")
    elif is_rank_zero():
        typer.echo(f"record: {record_path(spec)}")
        hint = wandb_sync_hint(training_dir(spec))
        if hint:
            typer.echo(f"wandb logged offline; to upload: {hint}")
    return written.record


NO_VERIFY = typer.Option(
    False,
    "--no-verify",
    help="use a trunk (train.init, or --checkpoint) whose bytes do not "
    "match the sha256 of the record beside it",
)


def skip_verify(no_verify: bool) -> None:
    """``--no-verify``: the trunk check is off for this process and the workers it starts."""
    if no_verify:
        from mincd_bench.models.trunk import NO_VERIFY as VAR

        os.environ[VAR] = "1"


PAPER_STEP_RECORD = "results/bench/methods.json"  # the measured paper-profile step on a 2-core CPU


def refuse_paper_on_cpu(accelerator: str | None) -> None:
    """InputError (one line, before any heavy work) when the paper profile would train on a CPU:
    the measured time of one of its steps there, and what to do instead; nothing with a GPU (torch
    is asked only where a GPU driver is present, so the refusal is quick)."""
    import json

    from mincd_bench.config import ROOT

    if accelerator not in (None, "auto", "cpu"):
        return
    if accelerator != "cpu" and any(Path(p).exists() for p in ("/proc/driver/nvidia", "/dev/kfd")):
        import torch

        if torch.cuda.is_available():
            return
    try:
        record = json.loads((ROOT / PAPER_STEP_RECORD).read_text())
        step_s = record["methods"]["matr"]["paper"]["train_step_ms"] / 1000
        rate = f"one MATR step takes about {step_s:.0f} s on a 2-core CPU ({PAPER_STEP_RECORD})"
    except (OSError, ValueError, KeyError, TypeError):
        rate = "its steps take tens of seconds each on a CPU"
    raise InputError(
        "--profile paper",
        f"expected a GPU or --yes: there is none here, and {rate}, so its 20 epochs take days; add "
        "--yes to start it anyway, or use --profile cpu",
    )


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("run")
    def run(
        method: str = typer.Option(..., help="matr | diffpnp | bpnp | mincd | matr_sn | oracle"),
        train: str = typer.Option(..., help="train scenes, comma-separated (e.g. office), or all"),
        test: str = typer.Option("all", help="test scenes, comma-separated, or all"),
        data: str = typer.Option(
            "synthetic", help="synthetic | a stand-in name | a prepared dataset path"
        ),
        profile: str = typer.Option("cpu", help="smoke | cpu | paper | a YAML path"),
        seed: int = typer.Option(0, min=0, max=2**31 - 1),
        epochs: int | None = typer.Option(None, min=1, help="override train.epochs"),
        set_: list[str] = SET,
        force: bool = typer.Option(
            False, help="run again from scratch even if a record or checkpoint exists"
        ),
        resume: bool = typer.Option(
            True, help="continue an interrupted run from its last checkpoint"
        ),
        stage2: bool = typer.Option(
            False,
            "--stage2",
            help="the comparison's stage 2 (stage2.enabled=true): every "
            "method from the trunk, own losses on from step 0, stage2.steps steps",
        ),
        retrain: bool = typer.Option(
            False,
            "--retrain",
            help="train even when committed stage-2 weights "
            "(results/stage2) match the run (implies --force)",
        ),
        accelerator: str | None = ACCELERATOR,
        devices: str | None = DEVICES,
        num_nodes: int | None = NUM_NODES,
        strategy: str | None = STRATEGY,
        precision: str | None = PRECISION,
        logger: list[str] = LOGGER,
        no_verify: bool = NO_VERIFY,
        yes: bool = typer.Option(
            False, "--yes", help="start a paper-profile training on a machine without a GPU"
        ),
    ):
        """Train METHOD on the train scenes, test on every test scene, write a run record; committed
        stage-2 weights that match the run are tested instead of training (--retrain trains)."""
        check_method(method)
        skip_verify(no_verify)
        if profile == "paper" and not yes:
            refuse_paper_on_cpu(accelerator)
        from mincd_bench.bench.reporting.records import RunSpec
        from mincd_bench.bench.running.trainer_settings import check_placement, settings
        from mincd_bench.rank import is_rank_zero

        overrides = list(set_) + ([f"train.epochs={epochs}"] if epochs is not None else [])
        overrides += stage2_on(profile, overrides) if stage2 else []
        overrides += trainer_overrides(
            trainer_options(accelerator, devices, num_nodes, strategy, precision, logger)
        )
        scenes = scene_list(train, "--train")
        spec = RunSpec(
            method=method,
            train=tuple(scenes or ()),
            test=tuple(scene_list(test, "--test") or ()),
            data=data,
            profile=profile,
            seed=seed,
            overrides=tuple(overrides),
        )
        check_placement(
            settings(spec.config.get("trainer"))
        )  # fail fast on a bad option (the config, resolved once)
        record = run_spec(spec, force or retrain, resume=resume, retrain=retrain)
        if record.checkpoint and is_rank_zero():
            typer.echo(
                f"training: {spec.train_id} (run {spec.run_id} tests it; a run of the same "
                "training on other test sets shares it)"
            )
            typer.echo(
                f"checkpoint: {record.checkpoint} (mincd-bench eval --checkpoint PATH tests it "
                f"elsewhere)"
            )
        if is_rank_zero():
            print_record(record)

    @app.command("commit-stage2")
    def commit_stage2(
        method: str = typer.Option(..., help="matr | diffpnp | bpnp | mincd | matr_sn"),
        train: str = typer.Option(..., help="train scenes, comma-separated (e.g. office)"),
        test: str = typer.Option(
            "all", help="test scenes of the fp32-vs-fp16 check, comma-separated, or all"
        ),
        data: str = typer.Option(
            "synthetic", help="synthetic | a stand-in name | a prepared dataset path"
        ),
        profile: str = typer.Option("cpu", help="smoke | cpu | paper | a YAML path"),
        seed: int = typer.Option(0, min=0, max=2**31 - 1),
        set_: list[str] = SET,
        dtype: str = typer.Option(
            "auto",
            help="auto (float16 when it leaves the test unchanged) | float16 | float32 (no fp16 "
            "test)",
        ),
    ):
        """Commit the finished stage-2 training of a run (`run --stage2` with the same options) as
        results/stage2/<train>/<method>-seed<k>.pt and .json (sha256, provenance, fp32-vs-fp16
        check)."""
        check_method(method)
        from mincd_bench.bench.reporting.records import RunSpec
        from mincd_bench.bench.running.stage2 import commit, portable, weights_path

        spec = RunSpec(
            method=method,
            train=tuple(scene_list(train, "--train") or ()),
            test=tuple(scene_list(test, "--test") or ()),
            data=data,
            profile=profile,
            seed=seed,
            overrides=tuple(list(set_) + stage2_on(profile, list(set_))),
        )
        record = commit(spec, dtype)
        check = record["fp16_check"]
        if check is None:
            pairs = record["test"]["pairs"]
            typer.echo(f"fp16 check skipped (--dtype {dtype}); {pairs} test pairs")
        else:
            typer.echo(
                f"fp16 check on {check['pairs']} test pairs: "
                + (
                    "unchanged"
                    if check["unchanged"]
                    else f"changed ({', '.join(check['means_differing']) or 'RR outcomes'})"
                )
                + f"; max per-pair IR difference {check['max_abs_pair_IR_diff']}"
            )
        typer.echo(
            f"wrote {portable(str(weights_path(spec)))} ({record['dtype']}, sha256 "
            f"{record['sha256'][:12]}) and its .json"
        )

    @app.command("eval")
    def eval_(
        method: str = typer.Option("oracle", help="oracle (learned methods: use --checkpoint)"),
        checkpoint: Path | None = typer.Option(
            None,
            help="a Lightning checkpoint of a learned method, or a "
            "trunk (results/trunk/matr-cpu.pt: MATR of --profile, not fine-tuned)",
        ),
        data: str = typer.Option("synthetic"),
        test: str = typer.Option("all", help="test scenes, comma-separated, or all"),
        profile: str = typer.Option("cpu"),
        seed: int = typer.Option(0, min=0, max=2**31 - 1),
        noise_px: float = typer.Option(0.0, min=0.0, help="oracle: Gaussian pixel noise sigma"),
        outliers: float = typer.Option(
            0.0, min=0.0, max=1.0, help="oracle: share of correspondences replaced by random pixels"
        ),
        set_: list[str] = SET,
        force: bool = typer.Option(
            False, help="test again even if a record of this checkpoint and test set exists"
        ),
        accelerator: str | None = ACCELERATOR,
        devices: str | None = DEVICES,
        num_nodes: int | None = NUM_NODES,
        strategy: str | None = STRATEGY,
        precision: str | None = PRECISION,
        no_verify: bool = NO_VERIFY,
    ):
        """Evaluate the oracle, or test a trained checkpoint, on the test scenes; writes a run
        record (a checkpoint is tested with the Trainer options and --profile's trainer section, not
        those it trained with)."""
        check_method(method)
        skip_verify(no_verify)
        from mincd_bench.bench.reporting.records import RunSpec
        from mincd_bench.bench.running.trainer_settings import check_placement, settings
        from mincd_bench.config import load_config
        from mincd_bench.rank import is_rank_zero

        given = trainer_options(accelerator, devices, num_nodes, strategy, precision)
        if checkpoint is not None:
            from mincd_bench.bench.reporting.records import writable_results_dir
            from mincd_bench.bench.running.execute import checkpoint_record, load_checkpoint_run

            if not checkpoint.is_file():
                raise InputError(checkpoint, "expected a checkpoint file (.ckpt)")
            writable_results_dir()  # before the model loads
            section = settings({**(load_config(profile).get("trainer") or {}), **given})
            check_placement(section)
            run = load_checkpoint_run(
                checkpoint,
                data=data,
                test_scenes=tuple(scene_list(test, "--test") or ()),
                overrides=list(set_),
                profile=profile,
            )
            record = run_spec(
                run.spec,
                force,
                executor=lambda spec, progress: checkpoint_record(run, progress, section),
            )
            if is_rank_zero():
                print_record(record)
            return
        if given:
            raise InputError(
                "--accelerator/--devices/--num-nodes/--strategy/--precision",
                "expected them only with --checkpoint (the oracle runs no Trainer)",
            )
        if method != "oracle":
            raise InputError(
                f"--method {method}", "expected oracle, or pass --checkpoint for a learned method"
            )
        overrides = list(set_) + [f"oracle.noise_px={noise_px}", f"oracle.outliers={outliers}"]
        spec = RunSpec(
            method="oracle",
            train=(),
            test=tuple(scene_list(test, "--test") or ()),
            data=data,
            profile=profile,
            seed=seed,
            overrides=tuple(overrides),
        )
        print_record(run_spec(spec, force))
