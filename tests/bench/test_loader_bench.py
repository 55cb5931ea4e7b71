"""benchmarks/loader.py on the tiny dataset (smoke profile): its wrappers find every stage of
the loader, the pyramid's searches are attributed per level, and the files are written."""

from __future__ import annotations

import json
import subprocess
import sys

from mincd_bench.config import ROOT


def test_loader_benchmark_writes_the_split_and_the_rates(tiny_prepared, tmp_path):
    cmd = [
        sys.executable,
        "benchmarks/loader.py",
        "--data",
        str(tiny_prepared),
        "--train",
        "office",
        "--profiles",
        "smoke",
        "--workers",
        "0,1",
        "--pairs",
        "2",
        "--samples",
        "2",
        "--out",
        str(tmp_path),
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    res = json.loads((tmp_path / "loader.json").read_text())
    smoke = res["profiles"]["smoke"]
    levels = len(smoke["split"]["level_points"])
    for phase in ("cold", "warm"):
        split = smoke["split"][phase]
        assert (
            len(split["searches_s"]) == 3 * levels - 2
        )  # neighbours per level, sub/upsampling between
        assert split["stages_s"]["read"] > 0 and split["stages_s"]["GT pairs"] > 0
        assert abs(sum(split["stages_s"].values()) - split["total_s"]) < 1e-6
    assert (
        smoke["split"]["warm"]["stages_s"]["read"] < smoke["split"]["cold"]["stages_s"]["read"]
    )  # frames cached
    assert [t["workers"] for t in smoke["throughput"]] == [0, 1]
    assert all(t["pairs_per_s"] > 0 and t["pairs_timed"] == 2 for t in smoke["throughput"])
    assert "| smoke |" in (tmp_path / "loader.md").read_text()
