"""The results table `mincd-bench run` prints: every cell whole on an 80-column console, with a
variant's own metrics in a table of their own."""

from __future__ import annotations

import io

from rich.console import Console

from mincd_bench.bench.reporting.records import RunSpec
from mincd_bench.commands.run import print_record
from tests.bench.fakes import fake_record

SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")


def test_a_mincd_record_fits_80_columns_with_its_own_metrics_apart():
    metrics = {
        s: {
            "IR": 0.125,
            "FMR": 0.5,
            "PIR": 0.25,
            "RR@0.05": 0.0625,
            "RR@0.1": 0.375,
            "RRE": 12.345,
            "RTE": 0.4567,
            "pairs": 142,
            "key_count": 1150.0,
            "key_precision": 0.0175,
            "key_recall": 0.355,
        }
        for s in SCENES
    }
    spec = RunSpec("mincd", ("office",), (), "synthetic-7scenes", "cpu")
    console = Console(width=80, file=io.StringIO(), record=True)
    print_record(fake_record(spec, metrics), console)
    lines = console.export_text().splitlines()
    assert "…" not in "\n".join(lines) and max(map(len, lines)) <= 80
    assert [line for line in lines if line.startswith("│ mean")] == [
        "│ mean       │ 12.5 │ 50.0 │ 25.0 │     6.2 │   37.5 │ 12.35 │ 0.457 │   142 │",
        "│ mean       │  1.15e+03 │        0.0175 │      0.355 │",
    ]
    assert lines[-1] == "IR/FMR/PIR/RR in %, RRE in deg, RTE in m; mean = mean of scene means."
