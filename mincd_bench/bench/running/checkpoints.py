"""A training's ``last.ckpt``: written atomically, every ``train.checkpoint_every_steps`` optimizer
steps and at every epoch end (with or without validation), on SIGINT/SIGTERM before the exit, and
resumed exactly where it stopped.

- :class:`AtomicCheckpointIO`: every Lightning checkpoint goes to a temp file beside its target,
  is fsynced and renamed over it (:func:`mincd_bench.atomic.atomic_path`). A failed write (disk
  full, a file-size limit) leaves the previous file as it was, removes the temp file and raises
  :class:`CheckpointWriteError`: one line naming the real target and what was kept.
- :class:`LastCheckpoint`: the callback that writes ``last.ckpt`` (the best checkpoint stays
  ModelCheckpoint's, by validation). It saves the global RNG states with it and puts them back
  on resume; on a first SIGINT/SIGTERM it saves at the end of the running step and raises
  :class:`TrainingInterrupted` (the CLI exits 130 with the step kept); a second signal stops
  at once (:class:`KeyboardInterrupt`; the last save stays).
- The train loader (:mod:`mincd_bench.data.resumable`) depends on the seed and the epoch only
  and skips the batches already trained on resume, so a resumed training ends on the same
  weights as one never interrupted.
"""

from __future__ import annotations

import os
import random
import signal
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.callbacks import Callback

from mincd_bench.atomic import atomic_path
from mincd_bench.errors import InputError

LAST = "last.ckpt"


class CheckpointWriteError(InputError):
    """A checkpoint that could not be written: ``where`` is its real path."""


class TrainingInterrupted(KeyboardInterrupt):
    """SIGINT/SIGTERM during a training, after ``last.ckpt`` was saved at ``step`` (the CLI: exit
    130; a table stops as on Ctrl-C)."""

    def __init__(self, signum: int, path: str, step: int):
        self.signum, self.path, self.step = int(signum), str(path), int(step)
        super().__init__(
            f"{signal.Signals(self.signum).name}: kept {self.path} at step {self.step}"
        )

    def __reduce__(self):
        return (type(self), (self.signum, self.path, self.step))

    def note(self) -> str:
        return (
            f"interrupted ({signal.Signals(self.signum).name}): kept {self.path} at step "
            f"{self.step}; the same command resumes from it"
        )


# What the last interruption of a training in this process kept, for the CLI's exit-130 line
# (None: no training ran; "" : one ran and nothing of it was saved).
interrupt_note: str | None = None


def _previous(path: Path) -> str:
    return (
        f"kept the previous {path.name} unchanged"
        if path.is_file()
        else "nothing was written (no previous file)"
    )


def write_checkpoint_file(checkpoint: dict[str, Any], path: str | Path) -> None:
    """``torch.save(checkpoint)`` to ``path`` atomically and fsynced; CheckpointWriteError on
    failure."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            torch.save(checkpoint, fh)
            fh.flush()
            os.fsync(fh.fileno())
    except (OSError, RuntimeError) as err:
        # torch.save's zip writer turns a failed write (disk full, a file-size limit) into a
        # RuntimeError when it closes the archive; the OSError is its context
        cause = err if isinstance(err, OSError) else err.__context__
        if not isinstance(cause, OSError):
            raise
        raise CheckpointWriteError(
            path, f"could not save the checkpoint ({cause.strerror or cause}); {_previous(path)}"
        ) from None


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's torch checkpoint IO with :func:`write_checkpoint_file` as its save."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        write_checkpoint_file(checkpoint, path)


def checkpoint_step(path: str | Path) -> tuple[int, str]:
    """``(global step, where in the training that is)`` of a saved checkpoint; one error line if
    torch cannot read it."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
        step = int(ckpt["global_step"])
    except (
        Exception
    ) as err:  # a truncated or foreign file: PytorchStreamReader, pickle, KeyError...
        raise InputError(
            path,
            f"expected a Lightning checkpoint torch can read, found: {type(err).__name__} "
            f"{str(err).splitlines()[0] if str(err) else ''}".rstrip()
            + "; delete it to start the training over",
        ) from None
    try:
        loader = ckpt["loops"]["fit_loop"]["state_dict"]["combined_loader"][0]
        where = f"epoch {int(loader['epoch']) + 1}, after {int(loader['batches'])} of its batches"
    except (KeyError, IndexError, TypeError):
        where = f"the end of epoch {int(ckpt.get('epoch', 0)) + 1}"
    return step, where


# ------------------------------------------------------------------- RNG states (weights_only-safe)


def rng_states() -> dict[str, Any]:
    """The global RNG states of torch (and CUDA), numpy and Python, as tensors and ints."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, state, py_gauss = random.getstate()
    out = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "keys": torch.from_numpy(np.asarray(keys, np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {
            "version": int(version),
            "state": torch.tensor(state, dtype=torch.int64),
            "gauss": py_gauss,
        },
    }
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def set_rng_states(states: dict[str, Any]) -> None:
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state(
        ("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"])
    )
    p = states["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["state"].tolist()), p["gauss"]))
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


# ----------------------------------------------------------------------------- the callback


class LastCheckpoint(Callback):
    """Writes ``dirpath/last.ckpt`` every ``every_steps`` optimizer steps (None: epoch ends only)
    and at every epoch end, and once more on SIGINT/SIGTERM before stopping; restores the RNG states
    saved with it. ``trainer.checkpoint_callback`` stays the best-by-validation ModelCheckpoint."""

    def __init__(self, dirpath: str | Path, every_steps: int | None):
        self.path = Path(dirpath) / LAST
        self.every = int(every_steps) if every_steps else None
        self.saved_step: int | None = None  # step of the last save by this process
        self.signal: int | None = None
        self._restore: dict[str, Any] | None = None
        self._handlers: dict[int, Any] = {}

    @property
    def state_key(self) -> str:
        return "LastCheckpoint"

    def state_dict(self) -> dict[str, Any]:
        return {"rng": rng_states()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._restore = state_dict.get("rng")

    # --- signals: a first one asks for a save at the end of the running step, a second one stops
    # now
    def _on_signal(self, signum, frame) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = int(signum)

    def on_train_start(self, trainer, pl_module) -> None:
        global interrupt_note
        resumed = (
            trainer.ckpt_path is not None
            and Path(trainer.ckpt_path).resolve() == self.path.resolve()
        )
        interrupt_note = (
            (
                f"interrupted: kept {self.path} at step {trainer.global_step} (the save resumed "
                f"from); the same command resumes from it"
            )
            if resumed
            else ""
        )
        import threading

        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._handlers[signum] = signal.getsignal(signum)
                signal.signal(signum, self._on_signal)

    def _restore_handlers(self) -> None:
        for signum, handler in self._handlers.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        self._handlers = {}

    def on_train_end(self, trainer, pl_module) -> None:
        global interrupt_note
        # finished: what follows (the test, the record) is not this callback's
        interrupt_note = None
        self._restore_handlers()

    def on_exception(self, trainer, pl_module, exception) -> None:
        self._restore_handlers()

    # --- RNG: put back where the saved run stood, just before its next step
    def _put_back_rng(self) -> None:
        if self._restore is not None:
            set_rng_states(self._restore)
            self._restore = None

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        self._put_back_rng()

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self._put_back_rng()

    # --- saves
    def save(self, trainer) -> None:
        global interrupt_note
        trainer.save_checkpoint(
            str(self.path), weights_only=False
        )  # the full state (and no log line a save)
        self.saved_step = int(trainer.global_step)
        interrupt_note = (
            f"interrupted: kept {self.path} at step {self.saved_step} (the last save); "
            "the same command resumes from it"
        )

    def _stop_if_asked(self, trainer) -> None:
        if self.signal is not None:
            if self.saved_step != trainer.global_step:
                self.save(trainer)
            raise TrainingInterrupted(self.signal, str(self.path), int(trainer.global_step))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = int(trainer.global_step)
        epoch_done = (
            trainer.fit_loop.epoch_loop.batch_progress.current.processed
            >= trainer.num_training_batches
        )
        if epoch_done:  # the epoch-end save follows (after this epoch's validation)
            return
        if self.every and step % self.every == 0 and step != self.saved_step:
            self.save(trainer)
        self._stop_if_asked(trainer)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        self.save(trainer)
        self._stop_if_asked(trainer)
