"""The trunk file: MATR weights (fp16) that a training starts from (``train.init``).

Written by ``mincd-bench pretrain`` (bench/running/pretrain.py) as
``results/trunk/matr-<profile>.pt`` beside its record ``matr-<profile>.json``. ``{"format",
"state_dict" (the Matr module's tensors, floats in fp16), "neighbor_limits", "profile", "steps",
"epochs", "config_digest"}``, read with ``weights_only=True``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch

from mincd_bench.atomic import atomic_path
from mincd_bench.config import ROOT, Config
from mincd_bench.errors import InputError

TRUNK_FORMAT = "mincd-bench-trunk/1"


def trunk_path(profile: str) -> Path:
    """The committed trunk of a profile: ``results/trunk/matr-<profile>.pt``."""
    return ROOT / "results" / "trunk" / f"matr-{profile}.pt"


def record_path_of(weights: Path) -> Path:
    return Path(weights).with_suffix(".json")


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ----------------------------------------------------------------------------- the trunk file
# set (by --no-verify): a trunk is used whatever its record's sha256 says
NO_VERIFY = "MINCD_NO_VERIFY"


def verify_trunk(path: str | Path) -> None:
    """InputError when the trunk's bytes do not match the sha256 of its record beside it
    (:func:`record_path_of`); no record, or ``$MINCD_NO_VERIFY`` set: nothing checked."""
    path = Path(path)
    record = record_path_of(path)
    if os.environ.get(NO_VERIFY) or not record.is_file():
        return
    try:
        expected = json.loads(record.read_text(encoding="utf-8")).get("sha256")
    except (ValueError, UnicodeDecodeError, AttributeError):
        expected = None
    if not isinstance(expected, str):
        raise InputError(
            record,
            "expected a trunk record: a JSON object with the trunk's sha256 "
            "(--no-verify uses the trunk without it)",
        )
    found = sha256_file(path)
    if found != expected:
        raise InputError(
            path,
            f"expected the sha256 its record {record.name} holds ({expected[:12]}...), found "
            f"{found[:12]}... (a changed or damaged file; --no-verify uses it anyway)",
        )


def save_trunk(path: Path, model, meta: dict[str, Any]) -> str:
    """Writes ``model.model`` (a MATR LightningModule's Matr) in fp16 with its neighbour limits;
    returns the file's sha256."""
    state = {
        k: (v.detach().cpu().half() if v.is_floating_point() else v.detach().cpu())
        for k, v in model.model.state_dict().items()
    }
    blob = {
        "format": TRUNK_FORMAT,
        "state_dict": state,
        "neighbor_limits": list(model.hparams.neighbor_limits or []),
        **meta,
    }
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)
    return sha256_file(path)


def read_trunk(path: str | Path) -> dict[str, Any]:
    """The trunk file as saved; InputError if it is missing or not a trunk."""
    path = Path(path)
    if not path.is_absolute():
        path = ROOT / path
    if not path.is_file():
        raise InputError(
            f"train.init {path}", "expected a trunk file (run `mincd-bench pretrain`) or scratch"
        )
    verify_trunk(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is the same user error
        raise InputError(
            path, f"expected a trunk written by `mincd-bench pretrain` ({type(err).__name__})"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != TRUNK_FORMAT:
        raise InputError(path, f"expected a trunk file of format {TRUNK_FORMAT}")
    if not isinstance(blob.get("state_dict"), dict) or not isinstance(
        blob.get("neighbor_limits"), list
    ):
        raise InputError(
            path,
            "expected a trunk with its state_dict (a mapping of tensors) and neighbor_limits "
            "(a list), as `mincd-bench pretrain` writes",
        )
    return blob


def is_trunk(path: str | Path) -> bool:
    """True for a readable trunk file (a Lightning checkpoint or anything else: False)."""
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - not a trunk, whatever it is
        return False
    return isinstance(blob, dict) and blob.get("format") == TRUNK_FORMAT


def init_path(cfg: Config) -> Path | None:
    """The trunk a training starts from (``train.init``), or None for ``scratch``."""
    init = str(cfg.train.init)
    if init == "scratch":
        return None
    path = Path(init)
    return path if path.is_absolute() else ROOT / path


def lr_key(cfg: Config) -> str:
    """The ``train`` key of the lr a training starts at: ``trunk_lr`` when it starts from a trunk
    and the key is set (a fine-tuning of the trunk), else ``lr`` (from scratch, or a config
    without ``trunk_lr``)."""
    return (
        "trunk_lr" if cfg.train.get("trunk_lr") is not None and init_path(cfg) is not None else "lr"
    )


def training_lr(cfg: Config) -> float:
    """The lr a training starts at (:func:`lr_key`)."""
    return float(cfg.train[lr_key(cfg)])


def load_trunk_into(model, path: str | Path) -> dict[str, Any]:
    """Loads a trunk's weights into ``model.model`` (a MATR LightningModule or a variant: strict,
    every tensor, every shape; a model with the paper's inputs gets the grey/ones trunk's input
    layers widened by :func:`~mincd_bench.models.inputs.expand_trunk`); returns the trunk file's
    contents."""
    from mincd_bench.models.inputs import expand_trunk

    blob = read_trunk(path)
    state = model.model.state_dict()
    weights = {
        k: v.to(state[k].dtype) if k in state else v
        for k, v in expand_trunk(blob["state_dict"], state).items()
    }
    try:
        model.model.load_state_dict(weights, strict=True)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0]
        raise InputError(
            f"train.init {path}", f"expected a trunk of this profile's MATR ({first})"
        ) from None
    return blob


def init_digest(cfg: Config) -> str | None:
    """sha256 of the trunk ``train.init`` names (part of every run id); None for scratch or when the
    file is missing (the run reports that when it starts)."""
    path = init_path(cfg)
    return sha256_file(path) if path is not None and path.is_file() else None
