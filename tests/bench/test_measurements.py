"""bench/reporting/measurements.py's writer: the JSON and Markdown pair a benchmark leaves in
results/bench."""

from __future__ import annotations

import json

import torch

from mincd_bench.bench.reporting.measurements import bench_meta, write_bench


def test_write_bench_writes_the_body_and_the_markdown_side_by_side(tmp_path, capsys):
    out = tmp_path / "sub" / "demo"
    body = {"meta": {"cpus": 2}, "results": [{"profile": "cpu", "step_s": 0.25}]}
    write_bench(out, body, "| a |\n", "demo")
    assert json.loads((tmp_path / "sub" / "demo.json").read_text()) == body
    assert (tmp_path / "sub" / "demo.md").read_text() == "| a |\n"
    assert capsys.readouterr().out == f"[demo] wrote {out}.json and {out}.md\n"


def test_bench_meta_names_the_machine_and_torch():
    meta = bench_meta()
    assert set(meta) == {"machine", "cpus", "torch", "date"} and meta["torch"] == torch.__version__
