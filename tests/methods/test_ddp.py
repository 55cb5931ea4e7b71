"""DDP on CPU (gloo, Lightning's `ddp` script launcher: rank 1 re-runs the command): the smoke
profile trains and tests on two processes, and the test metrics equal a single-process
evaluation of the same checkpoint, each test pair counted once; rank 0 saves every rank's
correspondences, each pair once, and rescoring them gives the record."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from mincd_bench.bench.reporting.records import read_record
from mincd_bench.bench.reporting.rescore import rescore_run
from mincd_bench.bench.running.execute import evaluate_checkpoint
from mincd_bench.config import ROOT
from mincd_bench.metrics.correspondences import RunCorrespondences
from tests.bench.test_trainer_settings import CPU_ONE

DDP_TWO = {**CPU_ONE, "strategy": "ddp", "devices": 2, "world_size": 2}


def test_smoke_run_on_two_cpu_processes_matches_one_process(tiny_prepared, results_dir):
    # 3 test pairs on 2 ranks: the distributed sampler gives rank 1 a repeat of pair 0 (4 evaluated)
    cmd = [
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
        "--accelerator",
        "cpu",
        "--devices",
        "2",
        "--strategy",
        "ddp",
        "--set",
        "eval.test_max_pairs=3",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in done.stdout + done.stderr  # two processes really ran

    records = sorted((results_dir / "runs").glob("*/record.json"))
    assert (
        len(records) == 1 and done.stdout.count("record: ") == 1
    )  # rank 0 alone writes and prints
    record = read_record(records[0])
    assert record.trainer == {"fit": DDP_TWO, "test": DDP_TWO}
    assert record.metrics["chess"]["pairs"] == 3.0 and record.mean["pairs"] == 3.0  # each pair once
    assert record.counts.train_steps == 2  # 2 steps per rank (smoke: max_steps_per_epoch 2)
    corr = RunCorrespondences.load(
        records[0].parent / "correspondences.npz"
    )  # rank 0 wrote every rank's pairs
    assert (
        sorted(p.pair_id for p in corr.pairs) == sorted({p.pair_id for p in corr.pairs})
        and len(corr.pairs) == 3
    )
    rescored, _ = rescore_run(
        records[0].parent
    )  # in the order the synced test metric counted them: exact
    assert json.dumps(rescored.metrics, sort_keys=True) == json.dumps(
        record.metrics, sort_keys=True
    )
    train_dir = Path(record.checkpoint).parent.parent
    assert sorted(p.name for p in (train_dir / "checkpoints").iterdir()) == [
        "best.ckpt",
        "last.ckpt",
    ]
    assert sorted(p.name for p in (train_dir / "logs").iterdir()) == [
        "version_0"
    ]  # one logger: rank 0's

    single = evaluate_checkpoint(
        Path(record.checkpoint), data=str(tiny_prepared), test_scenes=("chess",), progress=False
    )
    assert single.trainer == {"test": CPU_ONE}
    assert json.dumps(single.metrics, sort_keys=True) == json.dumps(
        record.metrics, sort_keys=True
    )  # NaN-aware
    assert json.dumps(single.mean, sort_keys=True) == json.dumps(record.mean, sort_keys=True)
