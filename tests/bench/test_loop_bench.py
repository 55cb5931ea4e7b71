"""benchmarks/loop.py on the tiny dataset (smoke profile): the plain steps are one epoch of the
train loader, the loop runs the profile's epochs, and the kept share is the ratio of the two
means."""

from __future__ import annotations

import json
import subprocess
import sys

from mincd_bench.config import ROOT
from tests.scripts import load_script


def test_loop_benchmark_times_one_epoch_plain_and_the_profile_epochs_in_the_loop(
    tiny_prepared, tmp_path
):
    cmd = [
        sys.executable,
        "benchmarks/loop.py",
        "--data",
        str(tiny_prepared),
        "--train",
        "office",
        "--profile",
        "smoke",
        "--set",
        "train.epochs=2",
        "--out",
        str(tmp_path),
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads((tmp_path / "loop.json").read_text())["result"]
    assert (r["profile"], r["epochs"], r["overrides"], r["num_workers"]) == (
        "smoke",
        2,
        ["train.epochs=2"],
        0,
    )
    assert r["train_pairs"] > 2
    assert r["plain_steps_timed"] == 2  # one epoch of the loop: smoke's train.max_steps_per_epoch
    assert r["loop_steps"] == 2 * 2
    assert r["loop_step_s"] == r["loop_wall_s"] / r["loop_steps"]
    assert r["ratio"] == r["plain_step_s"] / r["loop_step_s"]
    md = (tmp_path / "loop.md").read_text()
    assert f"| {r['loop_steps']} | {100 * r['ratio']:.0f} % |" in md
    assert f"({r['plain_steps_timed']} steps, each timed" in md


def test_the_loop_runs_two_validation_intervals_of_stage2_by_default():
    loop = load_script("benchmarks/loop.py", "loop_bench")
    cfg = loop.loop_config("cpu", [])  # stage 2: 1200 steps, validation every 200
    assert (cfg.stage2.steps, cfg.train.epochs, cfg.train.max_steps_per_epoch) == (400, 2, 200)
    assert loop.loop_config("cpu", [], 3).train.epochs == 3
    assert loop.loop_config("smoke", []).train.epochs == 1  # fewer epochs than two: the profile's
    assert loop.loop_config("smoke", ["train.epochs=5"]).train.epochs == 2
