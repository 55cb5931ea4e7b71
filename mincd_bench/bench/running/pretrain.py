"""`mincd-bench pretrain`: the MATR trunk that cpu-profile trainings start from (``train.init``).

On 2 CPU cores a few hundred steps teach MATR its patch level but not its pixel-point level, so the
project spends the compute once: MATR trains for hours on the pretraining rooms
(``synthetic-pretrain``: rooms of every style from seeds no evaluation set uses; its held-out rooms
validate) and the result is committed as ``results/trunk/matr-<profile>.pt`` (fp16 weights) beside
``matr-<profile>.json`` (command, config digest, data spec, steps, wall time, hardware, commit,
sha256, validation curve).

Training runs in pretraining epochs of ``pretrain.epoch_steps`` steps. Sample ``g`` of the whole
training (over every session) is pair ``perm_c[g mod N]`` of cycle ``c = g // N`` with its own
random generator ``[seed, g]``, and the torch generator is reseeded per step, so what a step sees
depends only on its position. At the end of each epoch: validation on the held-out rooms (IR, PIR,
FMR, RR), a full checkpoint (``last.ckpt``, written atomically: a kill at any moment leaves the
previous one), one lr step, and the trunk and its record are exported. A resumed training
continues exactly from the last epoch boundary (``last.ckpt``); on a machine without it, it
continues from the committed trunk (weights, epoch count and curve; the optimiser's moments start
afresh, which the record notes).
"""

from __future__ import annotations

import json
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback
from torch.utils.data import DataLoader, Dataset, Sampler

from mincd_bench.atomic import atomic_path, atomic_write_text
from mincd_bench.bench.running.trainer_settings import build_loggers, new_trainer, settings
from mincd_bench.config import Config, load_config
from mincd_bench.data.datamodule import I2PDataModule
from mincd_bench.data.pairs import Collate, PairDataset
from mincd_bench.data.registry import resolve_data
from mincd_bench.data.synthetic.catalogue import (
    pretrain_rooms,
    pretrain_train_scenes,
    pretrain_validation_scenes,
)
from mincd_bench.errors import InputError
from mincd_bench.log import info
from mincd_bench.methods.base import MatrMethod
from mincd_bench.models.trunk import (
    TRUNK_FORMAT,
    load_trunk_into,
    read_trunk,
    record_path_of,
    save_trunk,
    trunk_path,
)
from mincd_bench.processes import apply_threads

CURVE_KEYS = ("IR", "PIR", "FMR", "RR@0.05", "RR@0.1", "loss", "coarse_loss", "fine_loss")


def work_dir(profile: str) -> Path:
    """Where a pretraining keeps its full checkpoint and logs (not committed)."""
    from mincd_bench.bench.reporting.records import results_dir

    return results_dir() / "pretrain" / profile


# ----------------------------------------------------------------------------- data in step order


class StepDataset(Dataset):
    """Global sample ``g`` -> pair ``perm_c[g mod N]`` (``c = g // N``) drawn with
    ``rng [seed, g]``."""

    def __init__(self, pairs: PairDataset, seed: int):
        self.pairs = pairs
        self.seed = int(seed)
        self._perm: tuple[int, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.pairs)

    def pair_index(self, g: int) -> int:
        cycle, k = divmod(int(g), len(self.pairs))
        if self._perm is None or self._perm[0] != cycle:
            self._perm = (
                cycle,
                np.random.default_rng([self.seed, cycle, 4099]).permutation(len(self.pairs)),
            )
        return int(self._perm[1][k])

    def __getitem__(self, g: int):
        return self.pairs.sample(self.pair_index(g), np.random.default_rng([self.seed, int(g), 17]))


class EpochSampler(Sampler):
    """Yields the global sample numbers of pretraining epoch ``offset + epoch`` (``set_epoch`` by
    Lightning)."""

    def __init__(self, samples_per_epoch: int, offset_epochs: int = 0):
        self.n = int(samples_per_epoch)
        self.offset = int(offset_epochs)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __iter__(self):
        start = (self.offset + self.epoch) * self.n
        return iter(range(start, start + self.n))

    def __len__(self) -> int:
        return self.n


def spread(pairs: list, k: int) -> list:
    """``k`` pairs of each scene, evenly spaced over its fragments (all of them if it has fewer)."""
    by_scene: dict[str, list] = {}
    for p in pairs:
        by_scene.setdefault(p.scene, []).append(p)
    out = []
    for scene in sorted(by_scene):
        items = by_scene[scene]
        idx = np.unique(np.linspace(0, len(items) - 1, min(k, len(items))).round().astype(int))
        out += [items[i] for i in idx]
    return out


def train_rooms(cfg) -> str | None:
    """``pretrain.rooms`` as the record writes it ("A-B"; None = every room); bad values are an
    InputError."""
    if cfg.pretrain.rooms is None:
        return None
    rooms = pretrain_rooms(cfg.pretrain.rooms)
    return f"{rooms.start}-{rooms.stop - 1}"


class PretrainDataModule(I2PDataModule):
    """Train split in step order; validation = ``val_pairs_per_room`` pairs of each held-out room
    (the dataset's test split). With ``pretrain.rooms`` set, only that block of rooms trains (and
    only it and the held-out rooms are rendered)."""

    def __init__(self, cfg, data, seed: int = 0, offset_epochs: int = 0):
        if cfg.pretrain.rooms is None:
            super().__init__(cfg, data, seed=seed)
        else:
            super().__init__(
                cfg,
                data,
                train_scenes=pretrain_train_scenes(pretrain_rooms(cfg.pretrain.rooms)),
                test_scenes=pretrain_validation_scenes(),
                seed=seed,
                splits=("train", "test"),
            )
        self.offset_epochs = int(offset_epochs)

    def setup(self, stage: str | None = None) -> None:
        # a block of rooms: the scenes of it that the data has (the synthetic set renders all of
        # them)
        train = self._pairs("train", self.train_scenes, strict=self.train_scenes is None)
        val = self._pairs("test", self.test_scenes, strict=False)
        if not train:
            rooms = f" of rooms {train_rooms(self.cfg)}" if self.train_scenes is not None else ""
            raise InputError(self.data, f"expected train pairs{rooms} for pretraining, found none")
        if not val:
            raise InputError(
                self.data,
                "expected held-out rooms (a test split) to validate the trunk, found none",
            )
        self.datasets["train"] = PairDataset(train, self.cfg.data, True, self.seed)
        self.datasets["val"] = PairDataset(
            spread(val, int(self.cfg.pretrain.val_pairs_per_room)), self.cfg.data, False, self.seed
        )

    def train_dataloader(self) -> DataLoader:
        workers = int(self.cfg.data.num_workers)
        batch = int(self.cfg.train.batch_size)
        sampler = EpochSampler(int(self.cfg.pretrain.epoch_steps) * batch, self.offset_epochs)
        return DataLoader(
            StepDataset(self.datasets["train"], self.seed),
            batch_size=batch,
            sampler=sampler,
            num_workers=workers,
            collate_fn=Collate(self.sample_transform),
            persistent_workers=workers > 0,
        )


# ----------------------------------------------------------------------------- the loop's callback


@dataclass
class PretrainPlan:
    """What one `pretrain` call does: train up to ``target_epochs`` (over every session) or until
    ``hours`` of this call are spent (at an epoch boundary), whichever comes first."""

    profile: str
    data: str
    seed: int
    target_epochs: int | None
    hours: float | None
    overrides: tuple[str, ...]
    out: Path
    command: str

    @property
    def trunk_file(self) -> Path:
        """Where the trunk is exported (``trunk/`` of the results root for the default ``out``: the
        committed ``results/trunk/`` when ``$MINCD_RESULTS`` is unset; its record beside it)."""
        from mincd_bench.bench.reporting.records import results_dir

        if self.out == work_dir(self.profile):
            return results_dir() / "trunk" / trunk_path(self.profile).name
        return self.out / f"matr-{self.profile}.pt"

    def code_commit(self) -> str:
        """The checkout's commit, "+dirty" when a tracked file other than the trunk and its record
        differs (the export rewrites those two, which are tracked, so they say nothing of the
        code)."""
        from mincd_bench.bench.reporting.records import git_commit

        return git_commit(exclude=(self.trunk_file, record_path_of(self.trunk_file)))


class PretrainCallback(Callback):
    """Per-step seeding, the curve, the atomic epoch checkpoint and the trunk export."""

    def __init__(
        self, plan: PretrainPlan, cfg: Config, dm: PretrainDataModule, state: dict[str, Any]
    ):
        self.plan, self.cfg, self.dm = plan, cfg, dm
        self.state = state  # offset_epochs, wall_s, curve, resumed_from
        self._sums: dict[str, float] = {}
        self._count = 0
        self._t_call = time.time()
        self._t_epoch = time.time()
        self._epoch_s: list[float] = []

    # Lightning stores and restores this with the checkpoint
    def state_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(self.state))

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        sessions = self.state.get(
            "sessions", []
        )  # this call's list already holds the saved ones + this one
        self.state.update(state_dict)
        self.state["sessions"] = sessions

    def epochs_done(self, trainer) -> int:
        return self.state["offset_epochs"] + trainer.current_epoch

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        self._sums, self._count, self._t_epoch = {}, 0, time.time()
        self._lr = float(
            trainer.optimizers[0].param_groups[0]["lr"]
        )  # the epoch's (its lr step comes before its end)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        step = self.epochs_done(trainer) * int(self.cfg.pretrain.epoch_steps) + batch_idx
        torch.manual_seed(int(np.random.default_rng([self.plan.seed, step, 29]).integers(2**62)))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx: int) -> None:
        metrics = trainer.callback_metrics
        for key in ("loss", "coarse_loss", "fine_loss"):
            value = metrics.get(f"train/{key}_step", metrics.get(f"train/{key}"))
            if value is not None:
                self._sums[key] = self._sums.get(key, 0.0) + float(value)
        self._count += 1

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        epoch_s = time.time() - self._t_epoch
        self._epoch_s.append(epoch_s)
        self.state["wall_s"] = float(self.state.get("wall_s", 0.0)) + epoch_s
        done = self.epochs_done(trainer) + 1
        point: dict[str, Any] = {
            "epoch": done,
            "step": done * int(self.cfg.pretrain.epoch_steps),
            "hours": round(self.state["wall_s"] / 3600, 4),
            "epoch_s": round(epoch_s, 1),
            "lr": self._lr,
        }
        point.update(
            {f"train_{k}": round(v / max(1, self._count), 5) for k, v in self._sums.items()}
        )
        for key in ("IR", "PIR", "FMR", "RR@0.05", "RR@0.1"):
            value = trainer.callback_metrics.get(f"val/{key}")
            if value is not None:
                point[f"val_{key}"] = round(float(value), 5)
        self.state["curve"].append(point)
        self.state["steps"] = point["step"]
        self.state["epochs"] = done
        # The checkpoint holds this epoch as finished (Lightning resumes at the next one) and this
        # callback's state; written beside last.ckpt and renamed over it.
        with atomic_path(self.plan.out / "last.ckpt") as tmp:
            trainer.save_checkpoint(
                tmp, weights_only=False
            )  # the full state; says so (no log line an epoch)
        export_trunk(self.plan, self.cfg, pl_module, self.state, self.dm)
        info(
            f"[pretrain] epoch {done} step {point['step']} | "
            + " ".join(
                f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                for k, v in point.items()
                if k not in ("epoch", "step")
            ),
        )
        if self.plan.hours is not None:
            spent = time.time() - self._t_call
            if spent + float(np.mean(self._epoch_s)) > self.plan.hours * 3600:
                trainer.should_stop = True


def export_trunk(
    plan: PretrainPlan,
    cfg: Config,
    model: MatrMethod,
    state: dict[str, Any],
    dm: PretrainDataModule,
) -> Path:
    """Writes the trunk (fp16 weights) and its record beside it."""
    from mincd_bench.bench.reporting.records import config_digest, data_provenance, hardware
    from mincd_bench.data.standins import synthetic_spec

    weights = plan.trunk_file
    meta = {
        "profile": plan.profile,
        "steps": state["steps"],
        "epochs": state["epochs"],
        "config_digest": config_digest(cfg),
    }
    sha = save_trunk(weights, model, meta)
    sessions = list(state.get("sessions", []))
    record = {
        "format": TRUNK_FORMAT,
        "weights": weights.name,
        "sha256": sha,
        "dtype": "float16",
        "parameters": int(sum(p.numel() for p in model.model.parameters())),
        "profile": plan.profile,
        "config_digest": config_digest(cfg),
        "overrides": list(plan.overrides),
        "seed": plan.seed,
        "data": {
            "name": plan.data,
            "spec": synthetic_spec(plan.data),
            "train_rooms": train_rooms(cfg),
            **portable_paths(data_provenance(dm.resolved)),
        },
        "train_pairs": len(dm.datasets["train"]),
        "val_pairs": len(dm.datasets["val"]),
        "val_scenes": sorted({p.scene for p in dm.datasets["val"].pairs}),
        "neighbor_limits": list(model.hparams.neighbor_limits or []),
        "steps": state["steps"],
        "epochs": state["epochs"],
        "epoch_steps": int(cfg.pretrain.epoch_steps),
        "wall_hours": round(float(state.get("wall_s", 0.0)) / 3600, 4),
        "sessions": sessions,
        "git_commit": plan.code_commit(),
        "hardware": hardware(),
        "curve": state["curve"],
    }
    atomic_write_text(record_path_of(weights), json.dumps(record, indent=1))
    return weights


def portable_paths(data: dict[str, Any]) -> dict[str, Any]:
    """A data provenance with its folders relative to the data home (``$MINCD_DATA``) when under it:
    a trunk record names no machine's paths."""
    from mincd_bench.data.standins import data_home

    home = Path(os.path.abspath(data_home()))

    def rel(value):
        if isinstance(value, str) and Path(value).is_absolute():
            try:
                return Path(value).relative_to(home).as_posix()
            except ValueError:
                return value
        return value

    out = {k: rel(v) for k, v in data.items()}
    if isinstance(out.get("parameters"), dict):
        out["parameters"] = {
            k: rel(v) if k == "source" else v for k, v in out["parameters"].items()
        }
    return out


def _rel(path: Path) -> str:
    from mincd_bench.bench.reporting.records import root_relative

    return root_relative(path)


def read_trunk_record(path: Path) -> dict[str, Any]:
    """A trunk's record (JSON object); InputError for a file that is not one."""
    try:
        body = json.loads(Path(path).read_text(encoding="utf-8"))
    except (ValueError, OSError) as err:
        raise InputError(
            path,
            f"expected the trunk's record (JSON), could not read it ({type(err).__name__}); "
            "restore it or pass --fresh",
        ) from None
    if not isinstance(body, dict):
        raise InputError(
            path, f"expected the trunk's record (a JSON object), found {type(body).__name__}"
        )
    return body


# ----------------------------------------------------------------------------- the command's work


def _session(
    plan: PretrainPlan, cfg: Config, resumed_from: str, start_epoch: int
) -> dict[str, Any]:
    """One session's entry in the record, with the data spec and the block of rooms it trained on
    (the set may grow between sessions; the record's top-level ``data`` is the last session's)."""
    from mincd_bench.bench.reporting.records import hardware
    from mincd_bench.data.standins import synthetic_spec

    hw = hardware()
    return {
        "command": plan.command,
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "resumed_from": resumed_from,
        "start_epoch": start_epoch,
        "git_commit": plan.code_commit(),
        "where": hw.get("gpu") or f"cpu x{hw['cpu_count']}",
        "torch": hw["torch"],
        "data_spec": synthetic_spec(plan.data),
        "train_rooms": train_rooms(cfg),
    }


def next_lr(curve: list[dict[str, Any]], lr: float, gamma: float, epochs: int) -> float:
    """The lr a training continued from a trunk starts at: one step of ``gamma`` past the lr of the
    trunk's last epoch (its curve says it, whatever gammas its sessions used); for a record from
    before the curve held the lr, ``lr * gamma ** epochs`` (one gamma throughout)."""
    last = curve[-1].get("lr") if curve else None
    return float(last) * gamma if last is not None else lr * gamma**epochs


def pretrain(
    profile: str = "cpu",
    data: str | None = None,
    steps: int | None = None,
    hours: float | None = None,
    seed: int = 0,
    overrides: tuple[str, ...] = (),
    out: Path | None = None,
    progress: bool = True,
    fresh: bool = False,
) -> dict[str, Any]:
    """Trains (or continues) the MATR trunk of ``profile``; returns its record.

    ``steps``: the total number of steps (over every session) to reach, rounded up to whole
    pretraining epochs; ``hours``: this call's time budget (it stops at the last epoch boundary
    that fits). ``out`` (default ``results/pretrain/<profile>``; the trunk is then exported to
    ``results/trunk/``; elsewhere, into ``out``). ``fresh``: ignore any checkpoint and trunk.
    """
    if steps is None and hours is None:
        raise InputError("pretrain", "expected --steps or --hours (how long to train)")
    if steps is not None and steps < 1:
        raise InputError("--steps", f"expected a positive number of steps, found {steps}")
    if hours is not None and not hours > 0:
        raise InputError("--hours", f"expected a positive number of hours, found {hours}")
    cfg = load_config(profile, overrides)
    apply_threads()
    # the run's trainer settings (accelerator, precision, loggers) on one device: the pretraining
    # sampler is not a distributed one
    s = settings(cfg.get("trainer"))
    if s["devices"] not in ("auto", 1) or s["num_nodes"] != 1:
        raise InputError(
            f"trainer.devices {s['devices']}, num_nodes {s['num_nodes']}",
            "expected one device for pretrain (its epoch sampler is not distributed)",
        )
    s = {**s, "devices": 1}
    cfg.train.init = "scratch"  # the trunk itself starts from nothing (or from itself, below)
    cfg.train.lr_gamma = float(cfg.pretrain.lr_gamma)
    data = data or str(cfg.pretrain.data)
    train_rooms(cfg)  # a bad pretrain.rooms too
    # pretrain.lr (load_config checked it: positive): a session from the trunk file or from scratch
    # starts there instead of at next_lr (a warm restart); a resumed last.ckpt keeps its own
    # schedule
    restart_lr = None if cfg.pretrain.lr is None else float(cfg.pretrain.lr)
    resolve_data(
        data, create=False
    )  # a bad --data is an error even when there is nothing left to train
    epoch_steps = int(cfg.pretrain.epoch_steps)
    out = Path(out).resolve() if out is not None else work_dir(profile)  # relative: to the cwd
    out.mkdir(parents=True, exist_ok=True)
    command = (
        "mincd-bench " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv[1:]
        else "pretrain()"
    )
    plan = PretrainPlan(
        profile,
        data,
        seed,
        math.ceil(steps / epoch_steps) if steps else None,
        hours,
        tuple(overrides),
        out,
        command,
    )

    last = out / "last.ckpt"
    trunk_file = plan.trunk_file
    state: dict[str, Any] = {
        "offset_epochs": 0,
        "wall_s": 0.0,
        "curve": [],
        "steps": 0,
        "epochs": 0,
        "sessions": [],
    }
    ckpt = None
    saved: dict[str, Any] = {}
    trunk_blob = None
    if fresh:
        last.unlink(missing_ok=True)
        resumed_from = "scratch"
    elif last.is_file():
        ckpt = last
        try:
            saved = torch.load(last, map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - truncated, empty or foreign: the same fault
            raise InputError(
                last,
                f"expected a pretraining checkpoint torch can read ({type(err).__name__}); "
                "delete it to resume from the trunk, or pass --fresh",
            ) from None
        for key, value in saved.get("callbacks", {}).items():
            if key.startswith("PretrainCallback"):
                state.update(value)
        resumed_from = f"checkpoint {_rel(last)} (epoch {state['epochs']})"
    elif trunk_file.is_file():
        old = (  # read first: a damaged record is pretrain's own file, not one to --no-verify
            read_trunk_record(record_path_of(trunk_file))
            if record_path_of(trunk_file).is_file()
            else {}
        )
        trunk_blob = read_trunk(trunk_file)
        state.update(
            offset_epochs=int(trunk_blob.get("epochs", 0)),
            steps=int(trunk_blob.get("steps", 0)),
            epochs=int(trunk_blob.get("epochs", 0)),
            curve=list(old.get("curve", [])),
            wall_s=float(old.get("wall_hours", 0.0)) * 3600,
            sessions=list(old.get("sessions", [])),
        )
        resumed_from = (
            f"trunk {_rel(trunk_file)} (epoch {state['epochs']}; fresh optimiser moments)"
        )
    else:
        resumed_from = "scratch"
    if restart_lr is not None:
        if ckpt is not None:
            info(
                f"[pretrain] pretrain.lr={restart_lr:g} left alone: the resumed {last.name} keeps "
                f"its lr schedule"
            )
        else:
            resumed_from += f", lr restarted at {restart_lr:g} (pretrain.lr)"
    start_epoch = int(state["epochs"])
    if plan.target_epochs is not None and start_epoch >= plan.target_epochs:
        info(
            f"[pretrain] already at epoch {start_epoch} (step {state['steps']}) >= the {steps} "
            f"steps asked"
        )
        return read_trunk_record(record_path_of(trunk_file))
    state["sessions"] = list(state.get("sessions", [])) + [
        _session(plan, cfg, resumed_from, start_epoch)
    ]
    info(f"[pretrain] {profile} on {data}: from {resumed_from}; epochs of {epoch_steps} steps")

    L.seed_everything(seed, workers=True, verbose=False)
    dm = PretrainDataModule(cfg, data, seed=seed, offset_epochs=int(state["offset_epochs"]))
    dm.prepare_data()
    dm.setup("fit")
    state["sessions"][-1]["train_pairs"] = len(dm.datasets["train"])
    model = MatrMethod(cfg, neighbor_limits=trunk_blob["neighbor_limits"] if trunk_blob else None)
    if ckpt is None:
        model.prepare(dm, cache_dir=out)
        if trunk_blob is not None:
            load_trunk_into(model, trunk_file)
            cfg.train.lr = next_lr(
                state["curve"],
                float(cfg.train.lr),
                float(cfg.pretrain.lr_gamma),
                int(state["offset_epochs"]),
            )
        if restart_lr is not None:
            cfg.train.lr = restart_lr
        model.cfg.train.lr = cfg.train.lr
    else:
        model.hparams.neighbor_limits = saved["hyper_parameters"][
            "neighbor_limits"
        ]  # read once, above
    dm.set_sample_transform(model.sample_transform())
    callback = PretrainCallback(plan, cfg, dm, state)
    remaining = (
        (plan.target_epochs - int(state["offset_epochs"]))
        if plan.target_epochs is not None
        else 10**9
    )
    from mincd_bench.bench.running.harness import ProgressBar, ctrl_c_propagates

    callbacks: list[Callback] = [callback]
    if progress:
        callbacks.append(ProgressBar())
    trainer = new_trainer(
        s,
        max_epochs=remaining,
        logger=build_loggers(s, out),
        callbacks=callbacks,
        enable_progress_bar=progress,
        enable_checkpointing=False,
        num_sanity_val_steps=0,
        gradient_clip_val=cfg.train.grad_clip,
        log_every_n_steps=min(50, epoch_steps),
        enable_model_summary=False,
        use_distributed_sampler=False,
    )
    with ctrl_c_propagates(trainer):  # Ctrl-C: exit 130; the last epoch's checkpoint and trunk stay
        trainer.fit(model, datamodule=dm, ckpt_path=str(ckpt) if ckpt else None)
    return read_trunk_record(record_path_of(trunk_file))
