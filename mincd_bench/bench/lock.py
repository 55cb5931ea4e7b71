"""Per-run and per-training file locks, so that two runners on the same table never do the same work.

A lock is ``fcntl.flock`` on ``<results>/runs/.locks/<run_id>.lock`` (trainings:
``<results>/trainings/.locks/<train_id>.lock``). The kernel drops it when its holder exits, however
it exits (killed, out of memory), so no lock is ever left stuck; the lock file itself stays and is
harmless. Only rank 0 of a distributed run locks. The locks live outside the run folders, so ``--force`` may delete a run folder while
holding its lock. The holder re-checks for a finished record under the lock: a second runner
waits for the first, then reuses what it wrote.
"""

from __future__ import annotations

import fcntl
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import ContextManager, Iterator

from mincd_bench.bench.records import results_dir


@contextmanager
def file_lock(path: Path, what: str) -> Iterator[None]:
    """Holds an exclusive flock on ``path`` (created 0644) for the ``with`` body; when another
    process holds it, says so on stderr (one line naming ``what``) and waits for it.

    Only rank 0 of a distributed run locks: Lightning re-runs the command on every rank, and a
    rank > 0 waiting for rank 0's lock would never join the process group that rank 0 waits in."""
    from mincd_bench.methods.trainer_settings import is_rank_zero

    if not is_rank_zero():
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"waiting: another process is running {what} (lock {path})", file=sys.stderr, flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the last descriptor releases the lock


def run_lock(run_id: str) -> ContextManager[None]:
    """The lock of one run (its record)."""
    return file_lock(results_dir() / "runs" / ".locks" / f"{run_id}.lock", f"run {run_id}")


def training_lock(train_id: str) -> ContextManager[None]:
    """The lock of one training, shared by the runs that test it on different sets."""
    return file_lock(results_dir() / "trainings" / ".locks" / f"{train_id}.lock", f"training {train_id}")
