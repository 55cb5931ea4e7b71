"""Training and testing one learned method through Lightning; builds its run record.

A training lives in ``results/trainings/<train_id>``: checkpoints ``last`` and ``best`` (by
validation RR, ties broken by IR then PIR, among the epochs with the method's own losses on), CSV
logs and any other logger of ``trainer.loggers``, neighbour limits, and ``trained.json`` once
finished (with the chosen epoch and why, also the run record's ``selection``). Runs that differ
only in their test sets share it: the model is trained once and tested on each set. Placement,
precision and loggers come from the config's ``trainer`` section
(:mod:`mincd_bench.methods.trainer_settings`); under DDP every rank runs these functions, rank 0
alone writes ``trained.json`` (Lightning writes the checkpoints there).
"""

from __future__ import annotations

import json
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, RichProgressBar

from mincd_bench.bench.lock import training_lock
from mincd_bench.bench.records import RunRecord, RunSpec, atomic_write_text
from mincd_bench.config import Config, apply_overrides, load_config
from mincd_bench.data.datamodule import I2PDataModule
from mincd_bench.errors import InputError
from mincd_bench.methods import method_class
from mincd_bench.methods.trainer_settings import build_loggers, is_rank_zero, new_trainer, resolved, settings
from mincd_bench.models.trunk import init_digest, init_path, load_trunk_into


class ReportProgress(Callback):
    """In a table's worker process: sends the training's and the test's steps to the parent
    (:mod:`mincd_bench.bench.progress`), which shows them in its one progress display."""

    def __init__(self, target):
        self.target = target

    def _train(self, trainer: L.Trainer, force: bool = False) -> None:
        total = trainer.estimated_stepping_batches
        total = int(total) if total != float("inf") else 0
        epoch = min(trainer.current_epoch + 1, trainer.max_epochs)  # at the end Lightning counts one further
        self.target.progress(f"train epoch {epoch}/{trainer.max_epochs}", trainer.global_step, total, force)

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

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        self.target.progress("test", batch_idx + 1, self._test_total(trainer))

    def on_test_end(self, trainer, pl_module) -> None:
        total = self._test_total(trainer)
        self.target.progress("test", total, total, force=True)


def _reporting() -> list[Callback]:
    """``[ReportProgress]`` in a table's worker process (``table --jobs N``), else ``[]``."""
    from mincd_bench.bench.progress import reporter

    target = reporter()
    return [ReportProgress(target)] if target is not None else []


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
        best = getattr(trainer.checkpoint_callback, "best_model_score", None)
        new_best = selection is not None and (best is None or float(selection) > float(best))
        line = (f"epoch {trainer.current_epoch + 1}/{trainer.max_epochs}: validation {rr} {value(rr)}, "
                f"IR {value('IR')}, PIR {value('PIR')}" + (" (new best)" if new_best else ""))
        from mincd_bench.bench.progress import reporter

        target = reporter()
        if target is not None:  # a table's worker: the parent prints it with the run's name
            target.line(line)
        else:
            print(line, flush=True)


def build_trainer(cfg: Config, log_dir: Path, progress: bool = True, epochs: int | None = None,
                  profiler=None) -> L.Trainer:
    """The training Trainer: placement, precision and loggers from ``cfg.trainer``, checkpoints
    ``best`` (monitor ``val/selection``) and ``last`` in ``log_dir/checkpoints``; ``profiler`` for
    benchmarks/loop.py."""
    s = settings(cfg.get("trainer"))
    callbacks = [ModelCheckpoint(dirpath=str(log_dir / "checkpoints"), filename="best", monitor="val/selection",
                                 mode="max", save_last=True, save_top_k=1, auto_insert_metric_name=False)]
    callbacks.append(ValidationLine())
    callbacks += _reporting()
    if progress:
        callbacks.append(RichProgressBar(leave=False))
    steps = cfg.train.get("max_steps_per_epoch")
    return new_trainer(
        s, max_epochs=int(epochs if epochs is not None else cfg.train.epochs),
        logger=build_loggers(s, log_dir), callbacks=callbacks, enable_progress_bar=progress,
        limit_train_batches=int(steps) if steps else 1.0, num_sanity_val_steps=0,
        gradient_clip_val=cfg.train.get("grad_clip"), log_every_n_steps=min(10, int(steps)) if steps else 10,
        enable_model_summary=False, profiler=profiler,
    )


@contextmanager
def ctrl_c_propagates(trainer: L.Trainer) -> Iterator[None]:
    """Lightning answers Ctrl-C inside ``fit``/``test`` with a graceful shutdown and ``sys.exit(1)``;
    this turns that back into a KeyboardInterrupt, so the CLI exits 130 with its message and a
    table stops instead of counting a failed run and going on to the next."""
    try:
        yield
    except SystemExit:
        if not trainer.interrupted:
            raise
        raise KeyboardInterrupt from None


def train(spec: RunSpec, train_dir: Path, progress: bool = True, resume: bool = True):
    """Trains ``spec.method`` on ``spec.train`` (``()`` = every train scene) unless ``train_dir``
    already holds a finished training; returns ``(model, info)`` with the best checkpoint loaded."""
    done = train_dir / "trained.json"
    cls = method_class(spec.method)
    if done.is_file():
        info = json.loads(done.read_text())
        model = cls.load_from_checkpoint(info["checkpoint"], map_location="cpu")
        return model, {**info, "reused": True}
    cfg = load_config(spec.profile, spec.overrides)
    L.seed_everything(spec.seed, workers=True, verbose=False)
    dm = I2PDataModule(cfg, spec.data, train_scenes=list(spec.train) or None, seed=spec.seed, splits=("train",))
    dm.prepare_data()
    dm.setup("fit")
    start = time.perf_counter()
    model = cls(cfg)
    trunk = init_path(cfg)
    if trunk is not None:  # every method of a table starts from the same MATR weights
        load_trunk_into(model, trunk)
    model.prepare(dm, cache_dir=train_dir)
    dm.set_sample_transform(model.sample_transform())
    prepare_s = time.perf_counter() - start
    trainer = build_trainer(cfg, train_dir, progress, epochs=model.num_epochs())
    last = train_dir / "checkpoints" / "last.ckpt"
    start = time.perf_counter()
    with ctrl_c_propagates(trainer):
        trainer.fit(model, datamodule=dm, ckpt_path=str(last) if resume and last.is_file() else None)
    best = trainer.checkpoint_callback.best_model_path
    best = best if best and Path(best).is_file() else str(last)
    from mincd_bench.bench.execute import data_provenance

    selection = checkpoint_selection(model, best, f"RR@{cfg.eval.rr_thresholds[0]:g}")

    info = {"checkpoint": best, "train_s": time.perf_counter() - start, "prepare_s": prepare_s,
            "init": str(cfg.train.init), "init_sha256": init_digest(cfg),
            "train_steps": trainer.global_step, "epochs": model.num_epochs(),
            "train_pairs": len(dm.datasets["train"]), "val_pairs": len(dm.datasets["val"]),
            "train_scenes": sorted({p.scene for p in dm.datasets["train"].pairs}),
            "train_data": data_provenance(dm.resolved), "selection": selection, "trainer": resolved(trainer)}
    if is_rank_zero():
        atomic_write_text(done, json.dumps(info, indent=2, sort_keys=True))
    model = cls.load_from_checkpoint(best, map_location="cpu")
    return model, {**info, "reused": False}


def checkpoint_selection(model, checkpoint: str, rr_key: str) -> dict:
    """Which epoch the chosen checkpoint holds, and why: ``{"epoch", "eligible_from", "epochs", "why"}``.

    The best checkpoint is chosen by validation only among epochs trained with the method's own
    losses on (:meth:`~mincd_bench.methods.base.MatrMethod.own_losses_from`); ``last.ckpt``, used
    when no best checkpoint was written, holds the last epoch.
    """
    epoch = int(torch.load(checkpoint, map_location="cpu", weights_only=True)["epoch"])
    start, epochs, name = model.own_losses_from(), model.num_epochs(), model.own_losses_name()
    if Path(checkpoint).name.startswith("last"):
        why = "the last epoch (no best checkpoint by validation was written)"
    elif start >= epochs:
        why = f"best by validation {rr_key} (ties: IR, then PIR) of all epochs: none had {name} on (from epoch {start})"
    else:
        why = (f"best by validation {rr_key} (ties: IR, then PIR) among epochs {start}..{epochs - 1}, the ones with "
               f"{name} on" + (f"; epochs 0..{start - 1} were not eligible" if start else ""))
    return {"epoch": epoch, "eligible_from": start, "epochs": epochs, "why": why}


def evaluate_on(model, data: str, scenes: Sequence[str] = (), progress: bool = True, log_dir: Path | None = None,
                trainer: dict | None = None):
    """Tests ``model`` on ``scenes`` (``()`` = all) of the test split of ``data``; ``(dm, seconds,
    resolved trainer settings)``. ``trainer``: a ``trainer`` section (None: the model config's).

    Under DDP each rank tests its share of the pairs (the distributed sampler pads the last share
    with repeats); the test metric syncs and counts each pair once (its pair key)."""
    dm = I2PDataModule(model.cfg, data, test_scenes=list(scenes) or None, splits=("test",))
    dm.prepare_data()
    dm.setup("test")
    dm.set_sample_transform(model.sample_transform())
    model.set_test_scenes(dm.test_scene_names())
    s = settings(trainer if trainer is not None else model.cfg.get("trainer"))
    tester = new_trainer(s, logger=False, enable_checkpointing=False,
                       enable_progress_bar=progress,
                       callbacks=([RichProgressBar(leave=False)] if progress else []) + _reporting(),
                       enable_model_summary=False, default_root_dir=str(log_dir) if log_dir else None)
    start = time.perf_counter()
    with ctrl_c_propagates(tester):
        tester.test(model, datamodule=dm, verbose=False)
    return dm, time.perf_counter() - start, resolved(tester)


def _record(model, spec: RunSpec, dm, timings: dict, checkpoint, trainer: dict,
            train_info: dict | None = None) -> RunRecord:
    from mincd_bench.bench.execute import data_provenance

    per_scene, mean = model.test_results()
    correspondences = model.test_correspondences()  # every rank: under DDP it gathers (rank 0 writes)
    data = data_provenance(dm.resolved)
    if train_info is not None:
        data["train"] = train_info.get("train_data")
        data["train_scenes"] = train_info.get("train_scenes")
        data["init"] = {"from": train_info.get("init", "scratch"), "sha256": train_info.get("init_sha256")}
    return RunRecord(spec=spec, metrics=per_scene, mean=mean, config=model.cfg.to_dict(), data=data,
                     timings=timings, checkpoint=str(checkpoint) if checkpoint else None, trainer=trainer,
                     selection=dict((train_info or {}).get("selection") or {}), correspondences=correspondences)


def train_and_test(spec: RunSpec, train_dir: Path, progress: bool = True, resume: bool = True) -> RunRecord:
    """Trains (or reuses the finished training in ``train_dir``), then tests on ``spec.test`` of
    ``spec.test_data`` (or ``spec.data``), both with the spec's ``trainer`` settings; the record's
    ``trainer`` holds what each resolved to (``fit``: the training's, also when reused; ``test``)."""
    with training_lock(spec.train_id):  # a run testing the same training elsewhere waits, then reuses it
        model, info = train(spec, train_dir, progress, resume)
    section = load_config(spec.profile, spec.overrides).get("trainer")
    dm, test_s, tested = evaluate_on(model, spec.test_data or spec.data, spec.test, progress, train_dir, section)
    timings = {k: float(info[k]) for k in ("train_s", "prepare_s", "train_steps", "epochs", "train_pairs", "val_pairs")}
    timings.update({"test_s": test_s, "test_pairs": float(len(dm.datasets["test"])),
                    "training_reused": float(info["reused"])})
    return _record(model, spec, dm, timings, info["checkpoint"], {"fit": info.get("trainer"), "test": tested}, info)


def read_checkpoint(path: Path) -> dict:
    """The checkpoint's contents (read once, tensors only); an empty, truncated or foreign file is
    an InputError, not a pickle traceback."""
    where = f"--checkpoint {path}"
    if Path(path).stat().st_size == 0:
        raise InputError(where, "expected a Lightning checkpoint (.ckpt), found an empty file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - unpickling foreign bytes raises anything (KeyError, EOFError, ...)
        raise InputError(where, f"expected a Lightning checkpoint (.ckpt), found an unreadable file "
                                f"({type(err).__name__})") from err
    if not isinstance(blob, dict) or "state_dict" not in blob or "cfg" not in blob.get("hyper_parameters", {}):
        raise InputError(where, "expected a mincd-bench checkpoint (.ckpt), found no state_dict and config in it")
    return blob


def evaluate_checkpoint(checkpoint: Path, data: str = "synthetic", test_scenes: Sequence[str] = (),
                        overrides: Sequence[str] = (), progress: bool = True, trainer: dict | None = None,
                        profile: str = "cpu") -> RunRecord:
    """Tests a saved model on ``test_scenes`` of ``data``; the record (its spec names the
    checkpoint by sha256) is returned, not written. ``trainer``: where to test (a ``trainer``
    section; None: the defaults). A trunk file (``mincd-bench pretrain``) is tested as MATR of
    ``profile`` with the trunk's weights and neighbour limits, without fine-tuning."""
    import hashlib

    from mincd_bench.models.trunk import is_trunk, load_trunk_into

    if is_trunk(checkpoint):
        from mincd_bench.methods.base import MatrMethod

        method, hparams = "matr", {}
        model = MatrMethod(load_config(profile, ["train.init=scratch", *overrides]))
        model.hparams.neighbor_limits = load_trunk_into(model, checkpoint)["neighbor_limits"]
    else:
        blob = read_checkpoint(checkpoint)
        hparams = blob.get("hyper_parameters", {})
        method = hparams.pop("method_key", "matr")
        if overrides:  # before the model is built: its modules read their settings when constructed
            hparams["cfg"] = apply_overrides(hparams["cfg"], overrides)
        model = method_class(method)(**hparams)
        try:
            model.load_state_dict(blob["state_dict"])
        except RuntimeError as err:
            raise InputError(f"--checkpoint {checkpoint}", f"expected the weights of a {method} model: "
                                                           f"{str(err).splitlines()[0]}") from err
    dm, test_s, tested = evaluate_on(model, data, test_scenes, progress, trainer=trainer or {})
    spec = RunSpec(method=method, train=tuple(hparams.get("train_scenes", ())), test=tuple(test_scenes), data=data,
                   profile=str(model.cfg.get("profile", "cpu")), overrides=tuple(overrides),
                   checkpoint=hashlib.sha256(Path(checkpoint).read_bytes()).hexdigest()[:16])
    return _record(model, spec, dm, {"test_s": test_s}, checkpoint, {"test": tested})
