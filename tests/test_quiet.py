"""What the console keeps: Lightning's warnings are dropped, the suite's stay; --verbose shows
both."""

from __future__ import annotations

import os
import warnings

from mincd_bench.cli import main
from mincd_bench.quiet import VERBOSE, quiet_libraries


def _shown() -> list[str]:
    with warnings.catch_warnings(record=True) as got:
        quiet_libraries()
        for module in ("lightning.pytorch.utilities.data", "lightning", "mincd_bench.data.pairs"):
            warnings.warn_explicit(f"from {module}", UserWarning, "f.py", 1, module=module)
    return [str(w.message) for w in got]


def test_lightning_warnings_are_dropped_and_the_suites_kept(monkeypatch):
    monkeypatch.delenv(VERBOSE, raising=False)
    assert _shown() == ["from mincd_bench.data.pairs"]


def test_verbose_shows_them_all_and_reaches_worker_processes(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(VERBOSE, "")
    assert main(["--verbose", "data", "check", str(tmp_path / "nope")]) == 2
    assert os.environ[VERBOSE] == "1"  # a table's workers inherit it
    assert _shown() == [
        "from lightning.pytorch.utilities.data",
        "from lightning",
        "from mincd_bench.data.pairs",
    ]
