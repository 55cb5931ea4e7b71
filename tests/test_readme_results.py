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
