"""benchmarks/op_calls.py: its ATen-call counting per phase and its before/after summary (values
only; the counts of a real step are the benchmark's output in results/bench/, never here)."""

from __future__ import annotations

import torch
from torch.profiler import ProfilerActivity, profile, record_function

from tests.scripts import load_script


def bench_module():
    return load_script("benchmarks/op_calls.py", "bench_op_calls")


def test_counts_every_aten_call_and_the_top_level_ones_per_phase():
    ops = bench_module()
    x = torch.ones(3, requires_grad=True)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        with record_function("phase:forward"):
            y = (x * 2).sum()  # two top-level calls
        with record_function("phase:losses"):
            z = y + 1  # one
    counted = ops._count(prof)["calls"]
    assert counted["forward"]["top"] == 2 and counted["losses"]["top"] == 1
    assert counted["backward"] == {"all": 0, "top": 0} and counted["optimizer"] == {
        "all": 0,
        "top": 0,
    }
    assert counted["forward"]["all"] >= counted["forward"]["top"]  # sum calls ATen ops inside it
    assert counted["step"]["top"] == 3
    assert z.item() == 7.0


def test_summary_ratios_are_after_over_before():
    ops = bench_module()

    def run(total, top, times):
        calls = {p: {"all": 0, "top": 0} for p in ops.PHASES}
        calls["forward"] = {"all": total, "top": top}
        calls["step"] = {"all": total, "top": top}
        return {
            "calls": calls,
            "top_ops": [["aten::mm", top]],
            "step_s": times,
            "points_in_batch": 10,
        }

    runs = {
        "before": [run(1000, 400, [0.2, 0.4]), run(1000, 400, [0.3, 0.3])],
        "after": [run(600, 300, [0.1, 0.2]), run(600, 300, [0.15, 0.15])],
    }
    meta = {
        "profile": "smoke",
        "data": "x",
        "before": "abc",
        "steps": 2,
        "rounds": 2,
        "cpus": 2,
        "torch": "t",
        "threads": 2,
        "machine": "m",
        "load_before": 1.0,
        "load_after": 1.0,
        "date": "d",
    }
    out = ops.summarise(runs, meta)
    assert out["ratio"]["calls_all"] == 0.6 and out["ratio"]["calls_top"] == 0.75
    assert out["before"]["step_s_median"] == 0.3 and out["after"]["step_s_median"] == 0.15
    assert out["ratio"]["step_s"] == 0.5 and out["ratio"]["step_s_per_round"] == [
        0.15 / 0.3,
        0.15 / 0.3,
    ]
    md = ops.markdown(out)
    assert "| step | 1000 | 600 | 0.60 | 400 | 300 | 0.75 |" in md and "all: 60%, top: 75%" in md


def test_the_other_version_reads_the_prepared_folder_and_renders_nothing_shared(
    tiny_prepared, tmp_path, monkeypatch
):
    import argparse
    import json
    import subprocess

    ops = bench_module()
    assert ops.prepared_data(str(tiny_prepared), "smoke") == str(tiny_prepared.resolve())
    seen = {}

    def fake_run(cmd, cwd, capture_output, text, env):
        seen.update(cmd=cmd, env=env)
        return subprocess.CompletedProcess(cmd, 0, "RESULT " + json.dumps({"ok": 1}), "")

    monkeypatch.setattr(ops.subprocess, "run", fake_run)
    args = argparse.Namespace(profile="smoke", steps=1, scene="chess")
    scratch = tmp_path / "scratch-data"
    assert ops.child(tmp_path / "tree", args, "/prepared/folder", scratch) == {"ok": 1}
    assert seen["env"]["MINCD_DATA"] == str(scratch)
    assert seen["cmd"][seen["cmd"].index("--data") + 1] == "/prepared/folder"
