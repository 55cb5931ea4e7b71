"""CLI command modules. Each defines ``register(app, data_app)`` and adds its typer commands."""

from __future__ import annotations

import typer

from mincd_bench.errors import InputError
from mincd_bench.pixel_scale import SET_NOTE


def scene_list(text: str | None, option: str = "--scenes") -> list[str] | None:
    """``"a,b"`` -> ``["a", "b"]``; ``None`` or ``all`` -> ``None`` (= every scene); empty ->
    InputError."""
    if text is None or text.strip().lower() == "all":
        return None
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise InputError(option, f"expected comma-separated scene names or all, found {text!r}")
    return names


# The Trainer options of `run`, `eval` and `table` (one declaration, shared); None = the profile's
# value.
ACCELERATOR = typer.Option(
    None, "--accelerator", help="auto | cpu | gpu | cuda | mps (profile: trainer.accelerator)"
)
DEVICES = typer.Option(
    None, "--devices", help="auto | N | device indices like 0,2 (profile: trainer.devices)"
)
NUM_NODES = typer.Option(
    None, "--num-nodes", help="machines for one run (profile: trainer.num_nodes)"
)
STRATEGY = typer.Option(
    None, "--strategy", help="auto | ddp | ddp_find_unused_parameters_true | ... (trainer.strategy)"
)
PRECISION = typer.Option(
    None, "--precision", help="32 | 16-mixed | bf16-mixed (profile: trainer.precision)"
)
LOGGER = typer.Option(
    [], "--logger", help="csv | tensorboard | wandb (repeatable; csv is always on; wandb offline)"
)
# The config overrides of `run`, `eval` and `pretrain`.
SET = typer.Option([], "--set", help=f"config override KEY.PATH=VALUE (repeatable; {SET_NOTE})")


def trainer_options(
    accelerator: str | None = None,
    devices: str | None = None,
    num_nodes: int | None = None,
    strategy: str | None = None,
    precision: str | None = None,
    loggers: list[str] | None = None,
) -> dict:
    """The Trainer options given on the command line, as (part of) a ``trainer`` config section."""
    if devices is not None and devices.strip().isdigit():
        devices = int(devices)  # --devices 2 and --set trainer.devices=2 name the same run
    given = {
        "accelerator": accelerator,
        "devices": devices,
        "num_nodes": num_nodes,
        "strategy": strategy,
        "precision": precision,
        "loggers": list(loggers) if loggers else None,
    }
    return {k: v for k, v in given.items() if v is not None}


def trainer_overrides(section: dict) -> list[str]:
    """A ``trainer`` section as ``--set`` overrides (``trainer.devices=2``): part of the run's
    spec."""
    import json

    return [f"trainer.{k}={json.dumps(v)}" for k, v in section.items()]
