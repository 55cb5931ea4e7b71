"""Faults lose nothing: atomic checkpoint writes, interval saves, SIGTERM and kill -9 resumed to
the same weights as a training never interrupted (smoke profile, the tiny box-room set)."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from mincd_bench.bench.reporting.records import RunSpec, training_dir
from mincd_bench.bench.running import checkpoints, harness
from mincd_bench.bench.running.checkpoints import (
    CheckpointWriteError,
    TrainingInterrupted,
    write_checkpoint_file,
)
from tests.limits import under_file_size_limit

ROOT = Path(__file__).resolve().parents[2]


def _spec(data, *extra):
    # 2 epochs of 3 steps: step 4 is in the middle of the second epoch
    return RunSpec(
        "matr",
        ("chess",),
        (),
        data=str(data),
        profile="smoke",
        overrides=("train.epochs=2", "train.max_steps_per_epoch=3", *extra),
    )


def _weights(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_failed_write_keeps_the_previous_file_and_removes_the_temp_file(tmp_path, monkeypatch):
    target = tmp_path / "last.ckpt"
    write_checkpoint_file({"global_step": 3}, target)
    before = target.read_bytes()

    def disk_full(obj, fh, *args, **kwargs):
        fh.write(b"half a checkpoint")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoints.torch, "save", disk_full)
    with pytest.raises(CheckpointWriteError) as err:
        write_checkpoint_file({"global_step": 4}, target)
    assert str(err.value) == (
        f"{target}: could not save the checkpoint (No space left on device); "
        "kept the previous last.ckpt unchanged"
    )
    assert target.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [
        "last.ckpt"
    ]
    with pytest.raises(CheckpointWriteError, match="nothing was written"):
        write_checkpoint_file({"global_step": 1}, tmp_path / "new.ckpt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.ckpt"]


def test_a_save_past_the_file_size_limit_keeps_the_previous_file(tmp_path):
    """A real short write (``ulimit -f``): torch's zip writer reports it as a RuntimeError on
    closing the archive, with the OSError as its context."""
    target = tmp_path / "last.ckpt"
    write_checkpoint_file({"global_step": 3}, target)
    before = target.read_bytes()
    code = (
        "import sys, torch\n"
        "from mincd_bench.bench.running.checkpoints import (\n"
        "    CheckpointWriteError, write_checkpoint_file)\n"
        "try:\n"
        "    write_checkpoint_file({'w': torch.zeros(1 << 19)}, sys.argv[1])\n"
        "except CheckpointWriteError as err:\n"
        "    print(err)\n"
    )
    out = under_file_size_limit(1 << 20, code, str(target))
    assert (out.returncode, out.stderr, out.stdout) == (
        0,
        "",
        f"{target}: could not save the checkpoint (File too large); kept the previous "
        "last.ckpt unchanged\n",
    )
    assert target.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [
        "last.ckpt"
    ]


def test_a_disk_full_save_during_training_is_one_line_and_keeps_last(
    tiny_prepared, results_dir, monkeypatch, capsys
):
    from mincd_bench.cli import main

    args = [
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
        "--set",
        "train.max_steps_per_epoch=3",
        "--set",
        "train.checkpoint_every_steps=2",
    ]
    real_save, saves = torch.save, []

    def full_on_second(
        obj, fh, *a, **k
    ):  # step 2 saves, step 3 (the epoch's end) finds the disk full
        saves.append(obj["global_step"])
        if len(saves) == 2:
            fh.write(b"x" * 1000)
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, fh, *a, **k)

    monkeypatch.setattr(checkpoints.torch, "save", full_on_second)
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    last = next(results_dir.glob("trainings/*/checkpoints/last.ckpt"))
    assert err == [
        f"error: {last}: could not save the checkpoint (No space left on device); kept the "
        f"previous last.ckpt unchanged"
    ]
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] == 2
    assert not list(last.parent.glob(".*tmp"))


@pytest.fixture(scope="module")
def uninterrupted(tiny_prepared, tmp_path_factory):
    """The final last.ckpt of the 6-step training never interrupted."""
    out = tmp_path_factory.mktemp("whole")
    spec = _spec(tiny_prepared)
    harness.train(spec, spec.config, out, progress=False)
    return out / "checkpoints" / "last.ckpt"


def test_sigterm_mid_epoch_saves_then_the_rerun_resumes_to_the_same_weights(
    tiny_prepared, results_dir, uninterrupted, monkeypatch, capsys
):
    from mincd_bench.methods.base import MatrMethod

    spec = _spec(
        tiny_prepared, "train.checkpoint_every_steps=100"
    )  # no interval save: only the signal's
    step = MatrMethod.training_step

    def terminated_in_step_4(self, batch, batch_idx):
        if self.global_step == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # arrives inside the step; the step finishes first
        return step(self, batch, batch_idx)

    monkeypatch.setattr(MatrMethod, "training_step", terminated_in_step_4)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted) as stop:
        harness.train(spec, spec.config, training_dir(spec), progress=False)
    last = training_dir(spec) / "checkpoints" / "last.ckpt"
    assert (stop.value.step, stop.value.path) == (4, str(last))
    assert (
        stop.value.note()
        == f"interrupted (SIGTERM): kept {last} at step 4; the same command resumes from it"
    )
    assert signal.getsignal(signal.SIGTERM) == before  # the training's handler is gone again
    monkeypatch.setattr(MatrMethod, "training_step", step)
    capsys.readouterr()
    trained = harness.train(spec, spec.config, training_dir(spec), progress=False)
    assert (
        f"resuming from {last} at step 4 (epoch 2, after 1 of its batches)"
        in capsys.readouterr().out
    )
    assert trained.info.train_steps == 6
    assert _same(_weights(last), _weights(uninterrupted))


def test_a_killed_training_resumes_from_the_last_interval_save(
    tiny_prepared, results_dir, uninterrupted, monkeypatch, capsys
):
    """A crash without any cleanup (what kill -9 leaves): the rerun starts at the last interval
    save."""
    from mincd_bench.methods.base import MatrMethod

    spec = _spec(tiny_prepared, "train.checkpoint_every_steps=2")
    step = MatrMethod.training_step

    class Killed(BaseException):
        pass

    def dies_in_step_6(self, batch, batch_idx):
        if self.global_step == 5:
            raise Killed
        return step(self, batch, batch_idx)

    monkeypatch.setattr(MatrMethod, "training_step", dies_in_step_6)
    with pytest.raises(Killed):
        harness.train(spec, spec.config, training_dir(spec), progress=False)
    monkeypatch.setattr(MatrMethod, "training_step", step)
    capsys.readouterr()
    last = training_dir(spec) / "checkpoints" / "last.ckpt"
    harness.train(spec, spec.config, training_dir(spec), progress=False)
    # saves at step 2, the end of epoch 1 (step 3) and step 4: the rerun starts at 4
    assert (
        f"resuming from {last} at step 4 (epoch 2, after 1 of its batches)"
        in capsys.readouterr().out
    )
    assert _same(_weights(last), _weights(uninterrupted))


def test_a_truncated_last_checkpoint_is_one_line(tiny_prepared, results_dir):
    from mincd_bench.errors import InputError

    spec = _spec(tiny_prepared)
    last = training_dir(spec) / "checkpoints" / "last.ckpt"
    last.parent.mkdir(parents=True)
    last.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(
        InputError, match="expected a Lightning checkpoint torch can read.*delete it to start"
    ):
        harness.train(spec, spec.config, training_dir(spec), progress=False)


@pytest.mark.slow
def test_kill_9_of_the_cli_resumes_from_the_last_interval_save(tiny_prepared, tmp_path):
    """The real signal, on the CLI in a child process: killed once step 2's save is on disk."""
    env = {**os.environ, "MINCD_RESULTS": str(tmp_path / "results"), "OMP_WAIT_POLICY": "PASSIVE"}
    args = [
        sys.executable,
        "-m",
        "mincd_bench.cli",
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
        "--epochs",
        "4",
        "--set",
        "train.max_steps_per_epoch=3",
        "--set",
        "train.checkpoint_every_steps=2",
    ]
    child = subprocess.Popen(
        args, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    import time

    deadline = time.time() + 120
    while time.time() < deadline:
        found = list((tmp_path / "results").glob("trainings/*/checkpoints/last.ckpt"))
        if found:
            break
        time.sleep(0.05)
    child.kill()
    child.wait()
    step = torch.load(found[0], map_location="cpu", weights_only=True)["global_step"]
    out = subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert f"resuming from {found[0]} at step {step}" in out
