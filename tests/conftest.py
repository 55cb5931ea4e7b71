"""Shared fixtures: a tiny prepared dataset (box room, 2 scenes) for end-to-end method tests; no
committed stage-2 weights."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads OpenMP; see the Makefile

from mincd_bench.processes import keep_freed_memory  # noqa: E402

keep_freed_memory()  # as every CLI process


@pytest.fixture(scope="session")
def _empty_stage2(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("no-committed-stage2")


@pytest.fixture(autouse=True)
def _no_committed_weights(_empty_stage2, monkeypatch):
    """No test sees the repository's committed stage-2 weights (results/stage2) unless it points
    ``MINCD_STAGE2`` at them: a run that would reuse them trains, as the tests expect."""
    monkeypatch.setenv("MINCD_STAGE2", str(_empty_stage2))


@pytest.fixture(scope="session")
def tiny_prepared(tmp_path_factory) -> Path:
    """Prepared box-room pairs at 48x64 (the smoke image size): scenes chess and office, train +
    test."""
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from tests.data.box_room import make_dataset

    raw = make_dataset(tmp_path_factory.mktemp("raw") / "boxroom", frames=16, name="boxroom-test")
    out = tmp_path_factory.mktemp("prepared") / "boxroom"
    prepare_dataset(
        raw,
        out,
        PrepareOptions(
            fragment_frames=6, fragment_stride=3, voxel=0.02, val_every=3, overlap_threshold=0.3
        ),
    )
    return out


@pytest.fixture()
def results_dir(tmp_path, monkeypatch) -> Path:
    """Run records and checkpoints go to a temporary folder."""
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))
    return tmp_path / "results"
