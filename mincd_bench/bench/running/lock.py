"""Per-run and per-training locks, so that two runners on the same table never do the same work.

A run's lock is :func:`mincd_bench.file_lock.file_lock` on ``<results>/runs/.locks/<run_id>.lock``
(trainings: ``<results>/trainings/.locks/<train_id>.lock``). The locks live outside the run
folders, so ``--force`` may delete a run folder while holding its lock. The holder re-checks for a
finished record under the lock: a second runner waits for the first, then reuses what it wrote.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

from mincd_bench.bench.reporting.records import results_dir
from mincd_bench.file_lock import file_lock


def run_lock(run_id: str) -> AbstractContextManager[None]:
    """The lock of one run (its record)."""
    return file_lock(results_dir() / "runs" / ".locks" / f"{run_id}.lock", f"run {run_id}")


def training_lock(train_id: str) -> AbstractContextManager[None]:
    """The lock of one training, shared by the runs that test it on different sets."""
    return file_lock(
        results_dir() / "trainings" / ".locks" / f"{train_id}.lock", f"training {train_id}"
    )
