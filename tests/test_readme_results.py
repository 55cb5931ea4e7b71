"""The README's results block is the output of scripts/readme_results.py on the committed records,
never typed by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scripts import load_script

ROOT = Path(__file__).resolve().parent.parent


def _script():
    return load_script("scripts/readme_results.py", "readme_results")


def test_readme_results_block_is_the_commands_output():
    script = _script()
    held = script.readme_block((ROOT / "README.md").read_text())
    assert held == script.block(ROOT), "README.md's results block is stale: run `make readme`"


def test_the_block_reads_the_committed_trunk_record():
    script = _script()
    record = json.loads((ROOT / "results/trunk/matr-cpu.json").read_text())
    text = script.block(ROOT)
    assert f"sha256 {record['sha256'][:12]}" in text
    assert f"{record['steps']} steps" in text
    last = record["curve"][-1]
    assert (
        f"| validation, last epoch | {record['val_pairs']} | {100 * last['val_IR']:.1f} |" in text
    )


def test_replace_block_keeps_the_text_around_it():
    script = _script()
    text = f"before\n{script.BEGIN}\nold\n{script.END}\nafter\n"
    assert (
        script.replace_block(text, f"{script.BEGIN}\nnew\n{script.END}\n")
        == f"before\n{script.BEGIN}\nnew\n{script.END}\nafter\n"
    )
    with pytest.raises(ValueError):
        script.replace_block("no markers\n", "x")


def test_the_comparison_table_shows_each_paired_difference_its_interval_and_whether_it_resolves(
    tmp_path,
):
    script = _script()
    folder = tmp_path / "results/bench/comparison"
    folder.mkdir(parents=True)
    method = {
        "delta_IR": 0.0123,
        "delta_IR_ci": [0.004, 0.0204],
        "resolved_IR": True,
        "delta_RR@0.05": -0.01,
        "delta_RR@0.05_ci": [-0.03, 0.01],
        "resolved_RR@0.05": False,
        "delta_RR@0.1": -0.041,
        "delta_RR@0.1_ci": [-0.07, -0.012],
        "resolved": True,
        "mcnemar_p": 0.0061,
    }
    (folder / "office.json").write_text(
        json.dumps(
            {
                "train": "office",
                "profile": "cpu",
                "data": "synthetic",
                "seeds": [0],
                "test_pairs": 993,
                "control_mean": {"IR": 0.175, "RR@0.05": 0.04, "RR@0.1": 0.266},
                "methods": {"diffpnp": method, "matr_sn": {**method, "delta_IR": 0.02}},
                "matched": {"mincd": {**method, "control": "matr_sn", "delta_IR": -0.016}},
            }
        )
    )
    lines = script.comparison_tables(tmp_path)
    assert lines[-5:] == [
        "| method | ΔIR | ΔRR@0.05 | ΔRR@0.1 | McNemar p (RR@0.1) "
        "| resolved (IR / RR@0.05 / RR@0.1) |",
        "|---|---|---|---|---|---|",
        "| +Diff. PnP | +1.2 [+0.4, +2.0] | -1.0 [-3.0, +1.0] | -4.1 [-7.0, -1.2] | 0.006 "
        "| yes / no / yes |",
        "| MATR+SN | +2.0 [+0.4, +2.0] | -1.0 [-3.0, +1.0] | -4.1 [-7.0, -1.2] | 0.006 "
        "| yes / no / yes |",
        "| +MinCD-Net vs MATR+SN (same inputs) | -1.6 [+0.4, +2.0] | -1.0 [-3.0, +1.0] "
        "| -4.1 [-7.0, -1.2] | 0.006 | yes / no / yes |",
    ]
    text = " ".join(lines)
    assert (
        "seed(s) 0, 993 test pairs" in text
        and "MATR: IR 17.5 %, RR@0.05 4.0 %, RR@0.1 26.6 %" in text
    )
    assert script.comparison_tables(tmp_path / "none") == []
