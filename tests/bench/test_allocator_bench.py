"""benchmarks/allocator.py on the tiny dataset (smoke profile): the two allocator settings in
alternating child processes, each saying which it ran, paired step by step."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mincd_bench.bench.reporting.paired import paired_ratio
from mincd_bench.config import ROOT


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_allocator_benchmark_pairs_the_steps_of_both_settings(tiny_prepared, tmp_path):
    cmd = [sys.executable, "benchmarks/allocator.py", "--rounds", "2", "--steps", "3"]
    cmd += ["--threads", "1", "--profile", "smoke", "--data", str(tiny_prepared)]
    cmd += ["--out", str(tmp_path)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads((tmp_path / "allocator.json").read_text())
    result, runs = out["result"], out["runs"]
    assert result["allocator"] == {
        "default": "malloc defaults ($MINCD_MALLOC=default)",
        "kept": "mmap threshold 32 MiB, trim threshold 256 MiB",
    }
    assert [len(runs[c]) for c in ("default", "kept")] == [2, 2]  # one child per round
    for name in ("EPnP+LM layer", "MATR step"):
        assert result[name]["pairs"] == 6  # 2 rounds x 3 steps
        kept = [r["wall_s"] for run in runs["kept"] for r in run[name]]
        default = [r["wall_s"] for run in runs["default"] for r in run[name]]
        med = sorted(kept)[2:4], sorted(default)[2:4]
        ratio = result[name]["ratio_wall_s"]
        assert ratio["ratio"] == pytest.approx(sum(med[0]) / sum(med[1]))
        assert ratio == paired_ratio(kept, default).to_dict()  # the interval over these pairs
    md = (tmp_path / "allocator.md").read_text()
    assert "| MATR step | 6 | x" in md and "malloc defaults ($MINCD_MALLOC=default)" in md
