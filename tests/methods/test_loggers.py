"""`--logger`: TensorBoard event files and an offline wandb run beside the CSV logs, from one smoke
run."""

from __future__ import annotations

from pathlib import Path

import pytest

from mincd_bench.bench.running.trainer_settings import wandb_sync_hint
from mincd_bench.cli import main
from tests.methods.logs import logged_values


def test_smoke_run_with_tensorboard_and_wandb_loggers(
    tiny_prepared, results_dir, capsys, monkeypatch
):
    monkeypatch.setenv("WANDB_MODE", "offline")  # never the network
    rc = main(
        [
            "run",
            "--method",
            "matr",
            "--train",
            "chess",
            "--test",
            "chess",
            "--data",
            str(tiny_prepared),
            "--profile",
            "smoke",
            "--logger",
            "tensorboard",
            "--logger",
            "wandb",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0
    (train_dir,) = [
        p for p in (results_dir / "trainings").iterdir() if not p.name.startswith(".")
    ]  # not .locks
    assert sorted(p.name for p in train_dir.iterdir()) == [
        "checkpoints",
        "logs",
        "neighbor_limits.json",
        "tensorboard",
        "trained.json",
        "wandb",
    ]
    assert (train_dir / "logs" / "version_0" / "metrics.csv").is_file()  # csv stays on

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = (train_dir / "tensorboard" / "version_0").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"train/loss_step", "train/loss_epoch", "val/selection", "epoch"} <= set(tags)
    steps = acc.Scalars("train/loss_step")
    assert [e.step for e in steps] == [1]  # smoke: 2 steps, log_every_n_steps 2
    assert [e.value for e in steps] == pytest.approx(
        logged_values(train_dir, "train/loss_step"), rel=1e-6
    )  # = csv

    (offline,) = (train_dir / "wandb").glob("offline-run-*")
    assert f"wandb logged offline; to upload: wandb sync {offline}" in out


def test_wandb_sync_hint_lists_every_offline_run(tmp_path: Path):
    assert wandb_sync_hint(tmp_path) is None
    for name in ("offline-run-2", "offline-run-1", "latest-run"):
        (tmp_path / "wandb" / name).mkdir(parents=True)
    assert (
        wandb_sync_hint(tmp_path)
        == f"wandb sync {tmp_path}/wandb/offline-run-1 {tmp_path}/wandb/offline-run-2"
    )
