"""bench/running/lock.py and file_lock.py: two runners on the same run execute it once; a killed
holder
leaves no stuck lock."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from mincd_bench.bench.reporting.records import RunSpec, find_record
from mincd_bench.bench.running.launchers import run_one
from mincd_bench.bench.running.lock import run_lock
from mincd_bench.file_lock import file_lock

ROOT = Path(__file__).resolve().parents[2]


def test_two_runners_of_one_run_execute_it_once(results_dir, capsys):
    spec = RunSpec(method="oracle", train=(), test=("scene_a",), data="/nowhere", profile="smoke")
    calls = []

    def slow_executor(spec, progress=False):
        from tests.bench.fakes import fake_execute

        calls.append(spec.run_id)
        time.sleep(0.5)
        return fake_execute(spec, progress=progress)

    results = []
    threads = [
        threading.Thread(target=lambda: results.append(run_one(slow_executor, spec)))
        for _ in range(2)
    ]
    for t in threads:
        t.start()
        time.sleep(0.1)
    for t in threads:
        t.join()
    assert calls == [spec.run_id]
    assert [r[2] for r in results] == [None, None] and results[0][1].to_json() == results[1][
        1
    ].to_json()
    assert find_record(spec).to_json() == results[0][1].to_json()
    lock = results_dir / "runs" / ".locks" / f"{spec.run_id}.lock"
    assert capsys.readouterr().err.splitlines() == [
        f"waiting: another process is running run {spec.run_id} (lock {lock})"
    ]


def test_a_killed_holder_leaves_no_stuck_lock(tmp_path):
    path = tmp_path / "x.lock"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import fcntl, os, time; fd = os.open({str(path)!r}, os.O_RDWR | os.O_CREAT);"
            " fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline() == "held\n"
    holder.kill()
    holder.wait()
    start = time.perf_counter()
    with file_lock(path, "x"):
        pass
    assert time.perf_counter() - start < 1.0


def test_two_cli_runners_on_the_smoke_profile_train_once(tiny_prepared, results_dir):
    """Both runners start while this test holds the run's lock (so both must wait: no race on who
    comes first); once it is released, one trains and writes the record, the other reuses it."""
    env = {**os.environ, "MINCD_RESULTS": str(results_dir), "OMP_NUM_THREADS": "1"}
    argv = [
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
        "1",
    ]
    spec = RunSpec(
        "matr",
        ("chess",),
        ("chess",),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("train.epochs=1",),
    )
    with run_lock(spec.run_id):
        runners = [
            subprocess.Popen(
                argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            for _ in range(2)
        ]
        waited = []
        for runner in runners:
            lines = iter(runner.stderr.readline, "")
            waited.append(next((line for line in lines if line.startswith("waiting: ")), ""))
    assert (
        waited
        == [
            f"waiting: another process is running run {spec.run_id} "
            f"(lock {results_dir / 'runs' / '.locks' / f'{spec.run_id}.lock'})\n"
        ]
        * 2
    )
    outs = [runner.communicate(timeout=600)[0] for runner in runners]
    assert [r.returncode for r in runners] == [0, 0]
    record = results_dir / "runs" / spec.run_id / "record.json"
    assert sorted(f"record: {record}" in out for out in outs) == [False, True]
    assert sorted(f"reusing {record} (use --force to run again)" in out for out in outs) == [
        False,
        True,
    ]
    trainings = [p for p in (results_dir / "trainings").iterdir() if not p.name.startswith(".")]
    assert len(trainings) == 1 and [p.name for p in (trainings[0] / "logs").iterdir()] == [
        "version_0"
    ]
    checkpoint = (
        f"checkpoint: {trainings[0] / 'checkpoints' / 'best.ckpt'} "
        "(mincd-bench eval --checkpoint PATH tests it elsewhere)"
    )
    assert all(checkpoint in out.splitlines() for out in outs)
    training = (
        f"training: {spec.train_id} (run {spec.run_id} tests it; a run of the same training on "
        "other test sets shares it)"
    )
    assert trainings[0].name == spec.train_id and all(training in out.splitlines() for out in outs)
