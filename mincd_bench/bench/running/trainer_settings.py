"""Where and how a Lightning Trainer runs: the config's ``trainer`` section, checked, as Trainer
arguments; the loggers; the settings a Trainer resolved (for the run record).

The section (``experiments/profiles/paper.yaml``; ``--accelerator``, ``--devices``, ``--num-nodes``,
``--strategy``, ``--precision`` and ``--logger`` set it from the command line)::

    accelerator: auto   # auto | cpu | gpu | cuda | mps
    devices: auto       # auto (a CPU machine: 1; a GPU machine: every visible GPU) | N | "0,2"
    num_nodes: 1
    strategy: auto      # auto | ddp | ddp_find_unused_parameters_true | ... (Lightning's registry)
    precision: "32"     # 32 | 16-mixed | bf16-mixed
    loggers: [csv]      # csv (always on: the suite reads it) | tensorboard | wandb (offline)

Multi-process strategies must launch by re-running the command (Lightning's ``ddp`` script
launcher, or one task per device under SLURM): a spawned strategy (``ddp_spawn``) would keep the
test results in its worker processes. Lightning does everything distributed; the suite only
keeps writes on rank 0 (:func:`mincd_bench.rank.is_rank_zero`) and syncs its metrics through
torchmetrics.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from mincd_bench.errors import InputError, require_extra

DEFAULTS: dict[str, Any] = {
    "accelerator": "auto",
    "devices": "auto",
    "num_nodes": 1,
    "strategy": "auto",
    "precision": "32",
    "loggers": ["csv"],
}
ACCELERATORS = ("auto", "cpu", "gpu", "cuda", "mps")
PRECISIONS = ("32", "32-true", "16-mixed", "bf16-mixed")
LOGGERS = ("csv", "tensorboard", "wandb")
UNSUPPORTED_STRATEGY = ("spawn", "fork", "notebook")  # launchers whose workers keep the results


def settings(section: dict | None) -> dict[str, Any]:
    """The ``trainer`` section over :data:`DEFAULTS` (a config without one, e.g. an older
    checkpoint's, gets the defaults), checked; InputError names the bad key."""
    s = {**DEFAULTS, **(section or {})}
    unknown = sorted(set(s) - set(DEFAULTS))
    if unknown:
        raise InputError(f"trainer.{unknown[0]}", f"expected one of {', '.join(DEFAULTS)}")
    if str(s["accelerator"]) not in ACCELERATORS:
        raise InputError(
            f"trainer.accelerator {s['accelerator']}", f"expected one of {', '.join(ACCELERATORS)}"
        )
    s["devices"] = _devices(s["devices"])
    if not isinstance(s["num_nodes"], int) or s["num_nodes"] < 1:
        raise InputError(f"trainer.num_nodes {s['num_nodes']}", "expected a whole number >= 1")
    s["strategy"] = _strategy(str(s["strategy"]))
    s["precision"] = str(s["precision"])
    if s["precision"] not in PRECISIONS:
        raise InputError(
            f"trainer.precision {s['precision']}", f"expected one of {', '.join(PRECISIONS)}"
        )
    names = [s["loggers"]] if isinstance(s["loggers"], str) else list(s["loggers"] or [])
    bad = [n for n in names if n not in LOGGERS]
    if bad:
        raise InputError(f"trainer.loggers {bad[0]}", f"expected some of {', '.join(LOGGERS)}")
    s["loggers"] = ["csv"] + sorted({n for n in names if n != "csv"}, key=LOGGERS.index)
    for name in s["loggers"][1:]:  # before any work: a missing package is the user's to install
        require_extra(name, name, f"--logger {name}")
    return s


def _devices(value: Any) -> int | str:
    text = str(value).strip()
    if not isinstance(value, bool) and text.isdigit() and int(text) >= 1:
        return int(text)
    if text == "auto" or ("," in text and all(p.strip().isdigit() for p in text.split(","))):
        return text
    raise InputError(
        f"trainer.devices {value}",
        "expected auto, a number of devices >= 1, or device indices like 0,2",
    )


def _strategy(name: str) -> str:
    from lightning.pytorch.strategies import StrategyRegistry

    if name != "auto" and name not in StrategyRegistry.available_strategies():
        raise InputError(
            f"trainer.strategy {name}", "expected auto or a Lightning strategy name (ddp, ...)"
        )
    if any(word in name for word in UNSUPPORTED_STRATEGY):
        raise InputError(
            f"trainer.strategy {name}",
            "expected auto or a script-launched strategy (ddp, ...): a spawned one keeps the "
            "results",
        )
    return name


def run_identity(section: dict | None) -> dict[str, Any]:
    """The part of a ``trainer`` section that names a run (in its id): the checked values that
    differ from :data:`DEFAULTS`, loggers never (``{}`` for the defaults: ids from before the
    section stay)."""
    s, default = settings(section), settings(None)
    return {k: v for k, v in s.items() if k != "loggers" and v != default[k]}


def trainer_kwargs(s: dict[str, Any]) -> dict[str, Any]:
    """The checked :func:`settings` as ``L.Trainer`` keyword arguments (placement and precision)."""
    return {k: s[k] for k in ("accelerator", "devices", "num_nodes", "strategy", "precision")}


def new_trainer(s: dict[str, Any], **kwargs):
    """``L.Trainer(**trainer_kwargs(s), **kwargs)``; a placement Lightning cannot use here (no GPU
    for ``gpu``, device indices on the CPU, FSDP on the CPU) is an InputError naming the options."""
    import lightning as L
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    placement = trainer_kwargs(s)
    try:
        return L.Trainer(**placement, **kwargs)
    except (MisconfigurationException, ValueError, TypeError) as err:
        given = ", ".join(f"{k} {v}" for k, v in placement.items())
        raise InputError(
            f"trainer ({given})", f"a placement Lightning can use here: {str(err).splitlines()[0]}"
        ) from err


def check_placement(s: dict[str, Any]) -> None:
    """Fails fast (InputError) on a placement :func:`new_trainer` would refuse; builds nothing
    else."""
    new_trainer(
        s,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )


def build_loggers(s: dict[str, Any], log_dir: Path) -> list:
    """One Lightning logger per name of ``s["loggers"]``, writing under ``log_dir``: CSV in
    ``logs/``, TensorBoard in ``tensorboard/``, wandb in ``wandb/`` (offline unless ``WANDB_MODE``
    says otherwise)."""
    from lightning.pytorch.loggers import CSVLogger

    loggers: list = [
        CSVLogger(str(log_dir), name="logs")
    ]  # a new version_N per (re)start: a resume keeps old logs
    if "tensorboard" in s["loggers"]:
        from lightning.pytorch.loggers import TensorBoardLogger

        loggers.append(TensorBoardLogger(str(log_dir), name="tensorboard"))
    if "wandb" in s["loggers"]:
        from lightning.pytorch.loggers import WandbLogger

        os.environ.setdefault("WANDB_MODE", "offline")
        loggers.append(
            WandbLogger(project="mincd-bench", save_dir=str(log_dir), name=Path(log_dir).name)
        )
    return loggers


def wandb_sync_hint(log_dir: Path) -> str | None:
    """The ``wandb sync`` command that uploads the offline wandb runs under ``log_dir`` (None:
    none)."""
    runs = sorted((Path(log_dir) / "wandb").glob("offline-run-*"))
    return f"wandb sync {' '.join(str(r) for r in runs)}" if runs else None


def resolved(trainer) -> dict[str, Any]:
    """What a Trainer actually runs on (``auto`` resolved): recorded in every run record."""
    accel = type(trainer.accelerator).__name__.removesuffix("Accelerator").lower()
    strategy = re.sub(
        r"(?<=[a-z])(?=[A-Z])", "_", type(trainer.strategy).__name__.removesuffix("Strategy")
    ).lower()
    root = trainer.strategy.root_device
    out = {
        "accelerator": accel,
        "strategy": strategy,  # DDPStrategy -> ddp, SingleDeviceStrategy -> single_device
        "devices": int(trainer.num_devices),
        "num_nodes": int(trainer.num_nodes),
        "world_size": int(trainer.world_size),
        "precision": str(trainer.precision),
        "root_device": str(root),
    }
    if root.type == "cuda":
        import torch

        out["device_name"] = torch.cuda.get_device_name(root)
    return out
