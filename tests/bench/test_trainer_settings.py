"""The ``trainer`` config section: defaults, checks, command-line options, what a Trainer
resolves."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from mincd_bench.bench.reporting.records import RunSpec
from mincd_bench.bench.running.harness import build_trainer
from mincd_bench.bench.running.trainer_settings import (
    DEFAULTS,
    check_placement,
    resolved,
    run_identity,
    settings,
)
from mincd_bench.cli import main
from mincd_bench.commands import trainer_options, trainer_overrides
from mincd_bench.config import identity, load_config
from mincd_bench.errors import InputError

# what today's CPU machine gets by default (one process, one CPU device, full precision)
CPU_ONE = {
    "accelerator": "cpu",
    "strategy": "single_device",
    "devices": 1,
    "num_nodes": 1,
    "world_size": 1,
    "precision": "32-true",
    "root_device": "cpu",
}


def test_every_profile_inherits_the_paper_trainer_section_which_is_the_defaults():
    for profile in ("paper", "cpu", "smoke"):
        assert dict(load_config(profile).trainer) == DEFAULTS
    assert settings(None) == {
        "accelerator": "auto",
        "devices": "auto",
        "num_nodes": 1,
        "strategy": "auto",
        "precision": "32",
        "loggers": ["csv"],
    }


@pytest.mark.parametrize(
    "section, where",
    [
        ({"accelerator": "tpu9"}, "trainer.accelerator tpu9"),
        ({"devices": 0}, "trainer.devices 0"),
        ({"devices": "two"}, "trainer.devices two"),
        ({"num_nodes": 0}, "trainer.num_nodes 0"),
        ({"strategy": "ddq"}, "trainer.strategy ddq"),
        ({"strategy": "ddp_spawn"}, "trainer.strategy ddp_spawn"),
        ({"precision": "8-mixed"}, "trainer.precision 8-mixed"),
        ({"loggers": ["mlflow"]}, "trainer.loggers mlflow"),
        ({"gpus": 2}, "trainer.gpus"),
    ],
)
def test_a_bad_value_names_its_key(section, where):
    with pytest.raises(InputError) as err:
        settings(section)
    assert err.value.where == where


def test_checked_values_are_normalised():
    s = settings(
        {"devices": "2", "precision": 32, "loggers": ["wandb", "tensorboard", "csv", "wandb"]}
    )
    assert (s["devices"], s["precision"], s["loggers"]) == (
        2,
        "32",
        ["csv", "tensorboard", "wandb"],
    )
    assert settings({"devices": "0,2"})["devices"] == "0,2"


def test_command_line_options_become_overrides_of_the_section():
    given = trainer_options(
        accelerator="cpu",
        devices="2",
        strategy="ddp",
        precision="bf16-mixed",
        loggers=["tensorboard"],
    )
    overrides = trainer_overrides(given)
    assert overrides == [
        'trainer.accelerator="cpu"',
        "trainer.devices=2",
        'trainer.strategy="ddp"',
        'trainer.precision="bf16-mixed"',
        'trainer.loggers=["tensorboard"]',
    ]
    section = load_config(
        "smoke", overrides
    ).trainer  # devices is a string key (auto): "2" until settings()
    assert dict(section) == {
        "accelerator": "cpu",
        "devices": "2",
        "num_nodes": 1,
        "strategy": "ddp",
        "precision": "bf16-mixed",
        "loggers": ["tensorboard"],
    }
    assert settings(section)["devices"] == 2
    assert trainer_options() == {}


def test_loggers_do_not_change_the_run_id_but_placement_and_precision_do():
    base = RunSpec("matr", ("chess",), (), profile="smoke")
    logged = RunSpec(
        "matr", ("chess",), (), profile="smoke", overrides=('trainer.loggers=["tensorboard"]',)
    )
    two = RunSpec("matr", ("chess",), (), profile="smoke", overrides=("trainer.devices=2",))
    half = RunSpec(
        "matr", ("chess",), (), profile="smoke", overrides=('trainer.precision="bf16-mixed"',)
    )
    auto = RunSpec(
        "matr",
        ("chess",),
        (),
        profile="smoke",
        overrides=('trainer.devices="auto"', "trainer.num_nodes=1"),
    )
    assert (
        logged.run_id == base.run_id
        and logged.train_id == base.train_id
        and auto.run_id == base.run_id
    )
    assert len({base.run_id, two.run_id, half.run_id}) == 3
    # the defaults leave the config digest as it was before the section existed (old records are
    # reused)
    cfg = identity(load_config("smoke"))
    del cfg["trainer"]
    assert (
        base._config_digest
        == hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:16]
    )
    assert run_identity({"devices": "2", "precision": 32, "loggers": ["wandb"]}) == {"devices": 2}


def test_the_default_trainer_on_this_cpu_machine_is_one_cpu_process(tmp_path: Path):
    cfg = load_config("smoke")
    assert resolved(build_trainer(cfg, tmp_path, progress=False)) == CPU_ONE
    cfg.trainer.precision = "bf16-mixed"
    assert resolved(build_trainer(cfg, tmp_path, progress=False)) == {
        **CPU_ONE,
        "precision": "bf16-mixed",
    }


def test_a_placement_lightning_refuses_is_one_error_line(capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    with pytest.raises(InputError) as err:
        check_placement(settings({"accelerator": "gpu"}))
    assert (
        err.value.where
        == "trainer (accelerator gpu, devices auto, num_nodes 1, strategy auto, precision 32)"
    )
    assert (
        main(
            [
                "run",
                "--method",
                "matr",
                "--train",
                "chess",
                "--profile",
                "smoke",
                "--accelerator",
                "cpu",
                "--devices",
                "0,2",
            ]
        )
        == 2
    )
    assert capsys.readouterr().err.splitlines() == [
        "error: trainer (accelerator cpu, devices 0,2, num_nodes 1, strategy auto, precision 32): "
        "a placement Lightning can use here: `devices` selected with `CPUAccelerator` should be an "
        "int > 0."
    ]


@pytest.mark.parametrize("name", ["wandb", "tensorboard"])
def test_a_logger_whose_package_is_missing_is_one_line_with_its_install_command(
    name, monkeypatch, capsys
):
    import importlib.util

    from mincd_bench.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda m, *a: None if m == name else real(m, *a)
    )
    args = ["run", "--method", "matr", "--train", "chess", "--profile", "smoke", "--logger", name]
    assert main(args) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: --logger {name}: expected the {name} package, not installed: pip install "
        f'"mincd-bench[{name}]" (in a checkout: pip install -e ".[{name}]")'
    ]


def test_the_submitit_launchers_name_their_extra_when_submitit_is_missing(monkeypatch, capsys):
    import importlib.util

    from mincd_bench.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda m, *a: None if m == "submitit" else real(m, *a)
    )
    assert main(["table", "1", "--profile", "smoke", "--launcher", "slurm"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "error: --launcher slurm: expected the submitit package, not installed: pip install "
        '"mincd-bench[slurm]" (in a checkout: pip install -e ".[slurm]")'
    ]
