"""An exclusive file lock that a killed holder never leaves stuck, held by rank 0 only.

``fcntl.flock`` on a lock file: the kernel drops the lock when its holder exits, however it exits
(killed, out of memory); the lock file itself stays and is harmless. Used for the run and
training locks (:mod:`mincd_bench.bench.running.lock`) and for rendering a synthetic dataset once
(:mod:`mincd_bench.data.render_plan`).
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mincd_bench.rank import is_rank_zero


@contextmanager
def file_lock(path: Path, what: str) -> Iterator[None]:
    """Holds an exclusive flock on ``path`` (created 0644) for the ``with`` body; when another
    process holds it, says so on stderr (one line naming ``what``) and waits for it.

    Only rank 0 of a distributed run locks: Lightning re-runs the command on every rank, and a
    rank > 0 waiting for rank 0's lock would never join the process group that rank 0 waits in."""
    if not is_rank_zero():
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            from mincd_bench.log import warning

            warning(f"waiting: another process is running {what} (lock {path})")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the last descriptor releases the lock
