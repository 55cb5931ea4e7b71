"""The Lightning harness: trains one learned method and tests a model through Lightning Trainers.

A training lives in ``results/trainings/<train_id>``: checkpoints ``last`` and ``best`` (by
validation RR, ties broken by IR then PIR, among the epochs with the method's own losses on), CSV
logs and any other logger of ``trainer.loggers``, neighbour limits, and ``trained.json`` once
finished (:class:`TrainedInfo`: with the chosen epoch and why, also the run record's ``selection``).
Runs that differ only in their test sets share it: the model is trained once and tested on each set.
Placement, precision and loggers come from the config's ``trainer`` section
(:mod:`mincd_bench.bench.running.trainer_settings`); under DDP every rank runs these functions, rank
0 alone writes ``trained.json`` (Lightning writes the checkpoints there).
:mod:`mincd_bench.bench.running.execute` builds the run records from what these functions return.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, RichProgressBar

from mincd_bench.atomic import atomic_write_text
from mincd_bench.bench.reporting.records import RunSpec, data_provenance, from_root, root_relative
from mincd_bench.bench.running.checkpoints import (
    AtomicCheckpointIO,
    LastCheckpoint,
    TrainingInterrupted,
    checkpoint_step,
)
from mincd_bench.bench.running.progress import reporter
from mincd_bench.bench.running.trainer_settings import (
    build_loggers,
    new_trainer,
    resolved,
    settings,
)
from mincd_bench.config import Config
from mincd_bench.data.datamodule import I2PDataModule
from mincd_bench.errors import InputError
from mincd_bench.methods import method_class
from mincd_bench.methods.base import TrainingStats
from mincd_bench.models.trunk import init_digest, init_path, load_trunk_into, lr_key, training_lr
from mincd_bench.rank import is_rank_zero


class ReportProgress(Callback):
    """In a table's worker process: sends the training's and the test's steps to the parent
    (:mod:`mincd_bench.bench.running.progress`), which shows them in its one progress display."""

    def __init__(self, target):
        self.target = target

    def _train(self, trainer: L.Trainer, force: bool = False) -> None:
        total = trainer.estimated_stepping_batches
        total = int(total) if total != float("inf") else 0
        epoch = min(
            trainer.current_epoch + 1, trainer.max_epochs
        )  # at the end Lightning counts one further
        self.target.progress(
            f"train epoch {epoch}/{trainer.max_epochs}", trainer.global_step, total, force
        )

    def on_train_start(self, trainer, pl_module) -> None:
        self._train(trainer, force=True)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._train(trainer)

    def on_train_end(self, trainer, pl_module) -> None:
        self._train(trainer, force=True)

    @staticmethod
    def _test_total(trainer: L.Trainer) -> int:
        return int(sum(b for b in trainer.num_test_batches if b != float("inf")))

    def on_test_start(self, trainer, pl_module) -> None:
        self.target.progress("test", 0, self._test_total(trainer), force=True)

    def on_test_batch_end(
        self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0
    ) -> None:
        self.target.progress("test", batch_idx + 1, self._test_total(trainer))

    def on_test_end(self, trainer, pl_module) -> None:
        total = self._test_total(trainer)
        self.target.progress("test", total, total, force=True)


def _reporting() -> list[Callback]:
    """``[ReportProgress]`` in a table's worker process (``table --jobs N``), else ``[]``."""
    target = reporter()
    return [ReportProgress(target)] if target is not None else []


class TrainingDiverged(InputError):
    """A training whose loss or weights became NaN or infinite: it stops there, with no record."""


class FiniteTraining(Callback):
    """Stops a training at the first step whose loss, or whose weights after the update, are not
    finite (:class:`TrainingDiverged`, one line with the step); before ``last.ckpt`` saves that
    step."""

    def __init__(self, where: str):
        self.where = where

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        loss = outputs.get("loss") if isinstance(outputs, dict) else outputs
        step = trainer.global_step
        if isinstance(loss, torch.Tensor) and not bool(torch.isfinite(loss.detach()).all()):
            raise TrainingDiverged(
                self.where,
                f"expected a finite loss, found {float(loss.detach().float().mean())} "
                f"in step {step} (no record written; try a lower train.lr)",
            )
        for name, param in pl_module.named_parameters():
            if not bool(torch.isfinite(param.detach()).all()):
                raise TrainingDiverged(
                    self.where,
                    f"expected finite weights, found NaN or infinite values in {name} "
                    f"after step {step} (no record written; try a lower train.lr)",
                )


class ValidationLine(Callback):
    """Prints one line per validation epoch: the metrics that pick the best checkpoint (validation
    RR, then IR, then PIR) and whether this epoch is the new best (before ModelCheckpoint, which
    Lightning runs last, saves it)."""

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        metrics = trainer.callback_metrics
        rr = f"RR@{pl_module.cfg.eval.rr_thresholds[0]:g}"

        def value(key: str) -> str:
            v = metrics.get(f"val/{key}")
            return "—" if v is None else f"{float(v):.3f}"

        selection = metrics.get("val/selection")
        eligible = float(metrics.get("val/selection_eligible", 1.0)) > 0
        best = getattr(trainer.checkpoint_callback, "best_model_score", None)
        new_best = selection is not None and (best is None or float(selection) > float(best))
        mark = " (new best)" if new_best else ""
        if not eligible:  # a warm-up epoch: the best checkpoint is chosen among the later ones
            mark = " (before the method's own losses: not eligible as best)"
        say(
            f"epoch {trainer.current_epoch + 1}/{trainer.max_epochs}: validation {rr} {value(rr)}, "
            f"IR {value('IR')}, PIR {value('PIR')}{mark}"
        )


class ProgressBar(RichProgressBar):
    """Lightning's rich bar, counting epochs from 1 of N as the suite's own lines do (Lightning's
    says ``Epoch 0/N-1``)."""

    def __init__(self) -> None:
        super().__init__(leave=False)

    def _get_train_description(self, current_epoch: int) -> str:
        text = f"Epoch {current_epoch + 1}"
        if self.trainer.max_epochs is not None:
            text += f"/{self.trainer.max_epochs}"
        return f"{text:{len(self.validation_description)}}"


def say(line: str) -> None:
    """One line of a training's report: printed, or in a table's worker handed to the parent,
    which prints it with the run's name."""
    target = reporter()
    if target is not None:
        target.line(line)
    else:
        from mincd_bench.log import info

        info(line)


def start_line(cfg: Config, sha256: str | None = None, own_modules: bool = False) -> str:
    """What a training starts from (``sha256``: the trunk file's, :func:`init_digest`) and at which
    lr (``train.trunk_lr`` from a trunk when set; a variant's own modules, ``own_modules``, start
    fresh at ``train.lr``)."""
    start = (
        "scratch"
        if init_path(cfg) is None
        else f"the trunk {cfg.train.init} (sha256 {(sha256 or '?')[:12]})"
    )
    line = f"training from {start} at lr {training_lr(cfg):g} (train.{lr_key(cfg)})"
    if own_modules and lr_key(cfg) != "lr":
        line += f", the method's own modules from scratch at lr {float(cfg.train.lr):g} (train.lr)"
    return line


def build_trainer(
    cfg: Config, log_dir: Path, progress: bool = True, epochs: int | None = None, profiler=None
) -> L.Trainer:
    """The training Trainer: placement, precision and loggers from ``cfg.trainer``, checkpoints
    ``best`` (monitor ``val/selection``) and ``last`` (every ``train.checkpoint_every_steps`` steps,
    every epoch end and on SIGINT/SIGTERM: :mod:`mincd_bench.bench.running.checkpoints`) in
    ``log_dir/checkpoints``, all written atomically; ``profiler`` for benchmarks/loop.py."""
    s = settings(cfg.trainer)
    callbacks = [
        FiniteTraining(f"training {log_dir}"),
        ModelCheckpoint(
            dirpath=str(log_dir / "checkpoints"),
            filename="best",
            monitor="val/selection",
            mode="max",
            save_last=False,
            save_top_k=1,
            auto_insert_metric_name=False,
        ),
        LastCheckpoint(log_dir / "checkpoints", cfg.train.get("checkpoint_every_steps")),
    ]
    callbacks.append(ValidationLine())
    callbacks += _reporting()
    if progress:
        callbacks.append(ProgressBar())
    steps = cfg.train.max_steps_per_epoch
    return new_trainer(
        s,
        max_epochs=int(epochs if epochs is not None else cfg.train.epochs),
        logger=build_loggers(s, log_dir),
        callbacks=callbacks,
        enable_progress_bar=progress,
        limit_train_batches=int(steps) if steps else 1.0,
        num_sanity_val_steps=0,
        gradient_clip_val=cfg.train.grad_clip,
        log_every_n_steps=min(10, int(steps)) if steps else 10,
        enable_model_summary=False,
        profiler=profiler,
        plugins=[AtomicCheckpointIO()],
    )


@contextmanager
def ctrl_c_propagates(trainer: L.Trainer) -> Iterator[None]:
    """Lightning answers Ctrl-C inside ``fit``/``test`` with a graceful shutdown and
    ``sys.exit(1)``; this turns that back into a KeyboardInterrupt, so the CLI exits 130 with its
    message and a table stops instead of counting a failed run and going on to the next."""
    try:
        yield
    except SystemExit as err:
        if not trainer.interrupted:
            raise
        if isinstance(
            err.__context__, TrainingInterrupted
        ):  # last.ckpt was saved: say at which step
            raise err.__context__ from None
        raise KeyboardInterrupt from None


@dataclass(frozen=True)
class TrainedInfo:
    """A finished training, as its ``trained.json`` holds it: read back by every run that tests
    it."""

    checkpoint: str  # the chosen checkpoint: best by validation, else last
    train_s: float  # seconds in ``fit``
    prepare_s: float  # seconds of data setup and neighbour-limit calibration
    init: str  # ``train.init``: scratch or the trunk it started from
    init_sha256: str | None  # that trunk's sha256
    train_steps: int  # optimizer steps
    epochs: int
    train_pairs: int
    val_pairs: int
    train_scenes: list[str]
    train_data: dict[str, Any]  # the train data's provenance (records.data_provenance)
    selection: dict[str, Any]  # which epoch the checkpoint holds, and why (checkpoint_selection)
    trainer: dict[str, Any]  # what the fit's Trainer resolved to (trainer_settings.resolved)
    training_stats: dict[str, Any] = field(
        default_factory=dict
    )  # the method's training_summary of its steps

    def write(self, path: Path) -> None:
        """``path`` (atomic), the checkpoint relative to the results root (a root moved or named
        relatively still finds it)."""
        body = {**asdict(self), "checkpoint": root_relative(self.checkpoint)}
        atomic_write_text(path, json.dumps(body, indent=2, sort_keys=True))

    @classmethod
    def read(cls, path: Path) -> TrainedInfo:
        """The training of ``path``, its checkpoint as an absolute path; InputError for a file that
        is not such a record."""
        try:
            info = cls(**json.loads(Path(path).read_text(encoding="utf-8")))
        except (
            ValueError,
            TypeError,
        ) as err:  # not JSON, not UTF-8, not an object, keys missing or unknown
            raise InputError(
                path,
                f"expected the record of a finished training ({type(err).__name__}); delete it "
                "to train again",
            ) from None
        if not isinstance(info.checkpoint, str):
            raise InputError(
                path,
                "expected the record of a finished training (a checkpoint path); delete it "
                "to train again",
            )
        return replace(info, checkpoint=str(from_root(info.checkpoint)))


@dataclass
class Trained:
    """What :func:`train` hands over: the best checkpoint's model, its training, and whether that
    training was finished before (by a run that tested it elsewhere)."""

    model: Any
    info: TrainedInfo
    reused: bool


def run_datamodule(spec: RunSpec, cfg: Config, train: bool = True) -> I2PDataModule:
    """The one DataModule of a run: its train scenes of ``spec.data`` (with ``train``) and its test
    scenes of ``spec.test_data`` (or ``spec.data``), the train split seeded by the run's seed, the
    test split's fixed point subsets by seed 0 as every test of a model
    (:func:`test_datamodule`)."""
    return I2PDataModule(
        cfg,
        spec.data,
        train_scenes=list(spec.train) or None,
        test_scenes=list(spec.test) or None,
        seed=spec.seed,
        splits=("train", "test") if train else ("test",),
        test_data=spec.test_data or spec.data,
        test_seed=0,
    )


def test_datamodule(cfg: Config, data: str, scenes: Sequence[str] = ()) -> I2PDataModule:
    """A DataModule of the test split alone: ``scenes`` (``()`` = all) of ``data``."""
    return I2PDataModule(cfg, data, test_scenes=list(scenes) or None, splits=("test",))


def finished(train_dir: Path) -> bool:
    """Whether ``train_dir`` holds a finished training (its ``trained.json``)."""
    return (train_dir / "trained.json").is_file()


def train(
    spec: RunSpec,
    cfg: Config,
    train_dir: Path,
    progress: bool = True,
    resume: bool = True,
    dm: I2PDataModule | None = None,
) -> Trained:
    """Trains ``spec.method`` (with ``cfg``, the spec's resolved config) on ``spec.train`` (``()`` =
    every train scene) unless ``train_dir`` already holds a finished training; the best checkpoint
    is loaded. ``dm``: the run's DataModule (:func:`run_datamodule`; built here when None)."""
    done = train_dir / "trained.json"
    cls = method_class(spec.method)
    if finished(train_dir):
        info = TrainedInfo.read(done)
        return Trained(
            cls.load_from_checkpoint(info.checkpoint, map_location="cpu"), info, reused=True
        )
    L.seed_everything(spec.seed, workers=True, verbose=False)
    dm = dm if dm is not None else run_datamodule(spec, cfg)
    dm.prepare_data()
    dm.setup("fit")
    start = time.perf_counter()
    model = cls(cfg)
    trunk, trunk_sha256 = init_path(cfg), init_digest(cfg)  # the file hashed once
    if trunk is not None:  # every method of a table starts from the same MATR weights
        load_trunk_into(model, trunk)
    say(start_line(cfg, trunk_sha256, own_modules=bool(model.own_parameters())))
    model.prepare(dm, cache_dir=train_dir)
    dm.set_sample_transform(model.sample_transform())
    prepare_s = time.perf_counter() - start
    trainer = build_trainer(cfg, train_dir, progress, epochs=model.num_epochs())
    last = train_dir / "checkpoints" / "last.ckpt"
    resume_from = last if resume and last.is_file() else None
    if resume_from is not None:
        step, where = checkpoint_step(
            resume_from
        )  # a checkpoint torch cannot read: one line, before the fit
        say(f"resuming from {resume_from} at step {step} ({where})")
    start = time.perf_counter()
    with ctrl_c_propagates(trainer):
        trainer.fit(
            model, datamodule=dm, ckpt_path=str(resume_from) if resume_from is not None else None
        )
    best = trainer.checkpoint_callback.best_model_path
    best = best if best and Path(best).is_file() else str(last)
    rows = next(
        (c.rows for c in trainer.callbacks if isinstance(c, TrainingStats)), []
    )  # resumed: with the rows before
    info = TrainedInfo(
        checkpoint=best,
        train_s=time.perf_counter() - start,
        prepare_s=prepare_s,
        init=str(cfg.train.init),
        init_sha256=trunk_sha256,
        train_steps=trainer.global_step,
        epochs=model.num_epochs(),
        train_pairs=len(dm.datasets["train"]),
        val_pairs=len(dm.datasets["val"]),
        train_scenes=sorted({p.scene for p in dm.datasets["train"].pairs}),
        train_data=data_provenance(dm.resolved_for("train")),
        selection=checkpoint_selection(model, best, f"RR@{cfg.eval.rr_thresholds[0]:g}"),
        trainer=resolved(trainer),
        training_stats=model.training_summary(rows),
    )
    if is_rank_zero():
        info.write(done)
    return Trained(cls.load_from_checkpoint(best, map_location="cpu"), info, reused=False)


def checkpoint_selection(model, checkpoint: str, rr_key: str) -> dict:
    """Which epoch the chosen checkpoint holds, and why:
    ``{"epoch", "eligible_from", "epochs", "why"}``.

    The best checkpoint is chosen by validation only among epochs trained with the method's own
    losses on (:meth:`~mincd_bench.methods.base.MatrMethod.own_losses_from`); ``last.ckpt``, used
    when no best checkpoint was written, holds the last epoch.
    """
    epoch = int(torch.load(checkpoint, map_location="cpu", weights_only=True)["epoch"])
    start, epochs, name = model.own_losses_from(), model.num_epochs(), model.own_losses_name()
    if Path(checkpoint).name.startswith("last"):
        why = "the last epoch (no best checkpoint by validation was written)"
    elif start >= epochs:
        why = (
            f"best by validation {rr_key} (ties: IR, then PIR) of all epochs: none had {name} on "
            f"(from epoch {start})"
        )
    else:
        why = (
            f"best by validation {rr_key} (ties: IR, then PIR) among epochs {start}..{epochs - 1}, "
            f"the ones with "
            f"{name} on" + (f"; epochs 0..{start - 1} were not eligible" if start else "")
        )
    return {"epoch": epoch, "eligible_from": start, "epochs": epochs, "why": why}


def evaluate_on(
    model,
    dm: I2PDataModule,
    progress: bool = True,
    log_dir: Path | None = None,
    trainer: dict | None = None,
):
    """Tests ``model`` on the test split of ``dm`` (:func:`run_datamodule` or
    :func:`test_datamodule`); ``(seconds, resolved trainer settings)``. ``trainer``: a ``trainer``
    section (None: the model config's).

    Under DDP each rank tests its share of the pairs (the distributed sampler pads the last share
    with repeats); the test metric syncs and counts each pair once (its pair key)."""
    dm.prepare_data()
    dm.setup("test")
    dm.set_sample_transform(model.sample_transform())
    model.set_test_scenes(dm.test_scene_names())
    s = settings(trainer if trainer is not None else model.cfg.get("trainer"))
    tester = new_trainer(
        s,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=progress,
        callbacks=([ProgressBar()] if progress else []) + _reporting(),
        enable_model_summary=False,
        default_root_dir=str(log_dir) if log_dir else None,
    )
    start = time.perf_counter()
    with ctrl_c_propagates(tester):
        tester.test(model, datamodule=dm, verbose=False)
    return time.perf_counter() - start, resolved(tester)
