"""benchmarks/methods.py (Table 8 for every method) and Table 8 reading its methods.json.

Values only: the summary's ratios are step / MATR's step exactly, Table 8's four rows come from
methods.json (MATR's too, over matr.json); the timings themselves are checked by the benchmark's
output in results/bench/, never here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from mincd_bench.bench.reporting.measurements import load_measurements
from mincd_bench.config import ROOT
from tests.bench.test_tables import cell, setup_table
from tests.scripts import load_script

METHODS4 = ("matr", "diffpnp", "bpnp", "mincd")


def bench_module():
    return load_script("benchmarks/methods.py", "bench_methods")


def fake_timing(step_ms: dict[str, list[float]], params: dict[str, int]) -> dict:
    def run(ms, sections=None):
        return {
            "step_s": ms / 1000,
            "forward_s": 0.4 * ms / 1000,
            "losses_s": 0.1 * ms / 1000,
            "backward_s": 0.5 * ms / 1000,
            "losses": {"loss": 1.0, "pnp_valid": 1.0},
            "correspondences": [50],
            "sections": sections or {},
        }

    entries = {}
    for name, steps in step_ms.items():
        method = name.partition("@")[0]
        secs = {"LM": 0.002, "Sinkhorn reverse pass (backward)": 0.001} if method != "matr" else {}
        entries[name] = {
            "method": method,
            "overrides": [],
            "params": params[method],
            "steps": [run(ms, secs) for ms in steps],
        }
    entries["mincd"].update(score_threshold=0.5, max_keypoints_3d=100, detector_ms_uncached=0.3)
    return {
        "meta": {
            "gt_seeded": False,
            "train_init": "results/trunk/matr-cpu.pt",
            "points_in_batch": 4096,
            "image_size": [120, 160],
            "gt_pairs": [300],
            "threads": 2,
        },
        "entries": entries,
    }


def test_summary_ratios_extras_and_split_and_markdown():
    b = bench_module()
    steps = {
        "matr": [700.0, 720.0, 690.0],
        "diffpnp": [760.0, 800.0, 750.0],
        "bpnp": [900.0, 880.0, 1000.0],
        "mincd": [1100.0, 1050.0, 1200.0],
        "bpnp@before": [1100.0, 1150.0, 1120.0],
    }
    params = {"matr": 3_307_000, "diffpnp": 3_307_000, "bpnp": 3_307_000, "mincd": 3_606_000}
    mem = {
        m: {"peak_rss_mib": 800.0 + 10 * k, "setup_rss_mib": 500.0} for k, m in enumerate(METHODS4)
    }
    rows = b.summarise("cpu", fake_timing(steps, params), mem, "cpu")
    assert set(rows) == set(steps)
    matr = rows["matr"]["train_step_ms"]
    assert matr == 700.0
    for name, r in rows.items():
        assert r["ratio"] == r["train_step_ms"] / matr  # exactly
        assert r["step_min_ms"] == min(steps[name]) and r["step_max_ms"] == max(steps[name])
    assert rows["mincd"]["extra_params"] == 299_000 and rows["diffpnp"]["extra_params"] == 0
    assert rows["bpnp"]["extra_peak_memory_mb"] == 20.0 and rows["bpnp"]["peak_memory_mb"] == 820.0
    assert "peak_memory_mb" not in rows["bpnp@before"]
    split = rows["bpnp"]["split_ms"]
    assert split["LM"] == pytest.approx(2.0) and split[
        "Sinkhorn reverse pass (backward)"
    ] == pytest.approx(1.0)
    # forward + losses phases: (0.5 x 900 - 0.5 x 700) - 2 ms; backward: 0.5 x (900 - 700) - 1 ms
    assert split["other, losses phase (by difference)"] == pytest.approx(98.0)
    assert split["other, backward + Adam (by difference)"] == pytest.approx(99.0)
    body = {
        "meta": {
            "machine": "x86_64",
            "cpus": 2,
            "torch": "0.0",
            "device": "cpu",
            "date": "today",
            "data": "synthetic",
            "load": "idle",
            "memory": "peak RSS",
        },
        "profiles": {"cpu": {"meta": fake_timing(steps, params)["meta"], "rows": rows}},
    }
    md = b.markdown(body)
    assert (
        "| +BPnPNet | 900 | 880-1000 (120) | 3 | x1.29 [n = 3: no interval] | x1.11 | unresolved |"
        in md
    )
    assert "| +BPnPNet (before the cuts) | 1120 |" in md and "x1.60" in md
    assert "LM 2.0" in md and "K_P capped at 100" in md


def test_ratio_interval_pairs_steps_and_gives_the_verdict():
    b = bench_module()
    # MATR's steps swing with the load; each method's step k ran beside MATR's step k, so the pairs
    # keep their ratio: +Diff. PnP is x1.10 on every step (met: the whole interval at or below
    # x1.20)
    load = [1.0, 1.6, 1.1, 2.0, 1.3, 1.0, 1.8, 1.2]
    steps = {
        "matr": [700.0 * f for f in load],
        "diffpnp": [770.0 * f for f in load],
        "bpnp": [1.05 * 700.0 * f if k % 2 else 1.2 * 700.0 * f for k, f in enumerate(load)],
        "mincd": [1.3 * 700.0 * f for f in load],
        "bpnp@before": [1.5 * 700.0 * f for f in load],
    }
    params = {"matr": 1, "diffpnp": 1, "bpnp": 1, "mincd": 1}
    rows = b.summarise("cpu", fake_timing(steps, params), {}, "cpu")
    d = rows["diffpnp"]["ratio_interval"]
    assert (d["low"], d["ratio"], d["high"]) == pytest.approx((1.1, 1.1, 1.1), abs=1e-12) and d[
        "pairs"
    ] == 8
    assert rows["diffpnp"]["target_ratio"] == 1.2 and rows["diffpnp"]["verdict"] == "met"
    assert rows["mincd"]["target_ratio"] == 1.17 and rows["mincd"]["verdict"] == "not met"
    bp = rows["bpnp"]["ratio_interval"]
    # per-step ratios of 1.05 and 1.2: the target x1.11 lies inside the interval, the point above it
    assert (bp["low"], bp["ratio"], bp["high"]) == pytest.approx((1.05, 1.152, 1.2), abs=1e-12)
    assert bp["median_of_ratios"] == pytest.approx(1.125, abs=1e-12)
    assert rows["bpnp"]["verdict"] == "missed within noise"
    ab = rows["bpnp@before"]["after_over_before"]
    assert (ab["low"], ab["ratio"], ab["high"]) == pytest.approx((0.7, 0.768, 0.8), abs=1e-12)
    assert "verdict" not in rows["bpnp@before"]


def test_table8_reads_all_four_rows_from_methods_json(tmp_path):
    (tmp_path / "matr.json").write_text(
        json.dumps(
            {  # the MATR-only benchmark: Table 8 prefers methods.json
                "meta": {"cpus": 2},
                "results": [
                    {
                        "profile": "smoke",
                        "step_s": 0.5,
                        "parameters": {"total": 1},
                        "peak_rss_mib": 1.0,
                    }
                ],
            }
        )
    )
    fields = {
        m: {
            "train_step_ms": 100.0 * (k + 1),
            "params": 1_000_000 + 100_000 * k,
            "peak_memory_mb": 500.0 + k,
            "device": "CPU x2, peak RSS",
            "ratio": float(k + 1),
        }
        for k, m in enumerate(METHODS4)
    }
    (tmp_path / "methods.json").write_text(
        json.dumps({"meta": {}, "methods": {m: {"smoke": f} for m, f in fields.items()}})
    )
    measurements = load_measurements(tmp_path)
    assert {measurements[(m, "smoke")]["file"] for m in METHODS4} == {"methods.json"}
    from mincd_bench.bench.reporting.tables import render_table

    plan, env = setup_table(8, (0,))
    rt = render_table(plan, {}, {}, env, measurements=measurements)
    for label, m in (
        ("Baseline", "matr"),
        ("+Diff. PnP", "diffpnp"),
        ("+BPnPNet", "bpnp"),
        ("+MinCD-Net", "mincd"),
    ):
        runtime, params, memory = (
            cell(rt, "efficiency", label, c) for c in ("Runtime/ms", "Param/M", "GPU memory/MB")
        )
        assert runtime.status == "ok" and runtime.ours == fields[m]["train_step_ms"]
        assert (
            params.ours == pytest.approx(fields[m]["params"] / 1e6)
            and memory.ours == fields[m]["peak_memory_mb"]
        )
    md = rt.to_markdown()
    assert (
        "| +BPnPNet · ours | 300" in md
        and "not run" not in md.split("### efficiency")[1].split("RR")[0]
    )
    assert "(methods.json)" in md


@pytest.mark.slow
def test_the_benchmark_on_the_smoke_profile_writes_methods_json(tiny_prepared, tmp_path):
    cmd = [
        sys.executable,
        "benchmarks/methods.py",
        "--profiles",
        "smoke",
        "--steps",
        "1",
        "--before",
        "smoke",
        "--data",
        str(tiny_prepared),
        "--out",
        str(tmp_path),
    ]
    done = subprocess.run(
        cmd,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    body = json.loads((tmp_path / "methods.json").read_text())
    assert set(body["methods"]) == set(METHODS4)
    matr = body["methods"]["matr"]["smoke"]["train_step_ms"]
    for m in METHODS4:
        row = body["methods"][m]["smoke"]
        assert row["ratio"] == row["train_step_ms"] / matr and row["steps_timed"] == 1
        assert row["peak_memory_mb"] > 0 and row["params"] > 0
    rows = body["profiles"]["smoke"]["rows"]
    assert {"diffpnp@before", "bpnp@before"} <= set(rows)
    assert (
        rows["mincd"]["keypoints_3d"] == rows["mincd"]["max_keypoints_3d"]
    )  # K_P held at the paper's share
    assert body["profiles"]["smoke"]["meta"]["gt_seeded"] is True
    inputs = body["profiles"]["smoke"]["meta"]["inputs"]  # each method on its own inputs
    assert (inputs["matr"], inputs["diffpnp"], inputs["mincd"]) == ("matr", "matr", "paper")
    assert "## Profile `smoke`" in (tmp_path / "methods.md").read_text()
