"""benchmarks/loop.py on the tiny dataset (smoke profile): the plain steps are one epoch of the
train loader, the loop runs the profile's epochs, and the kept share is the ratio of the two
means."""

from __future__ import annotations

import json
import subprocess
import sys

from mincd_bench.config import ROOT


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
