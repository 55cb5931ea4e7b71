"""Worker processes that are the parallelism: each gets one BLAS/OpenMP thread."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def one_thread_per_process() -> Iterator[None]:
    """Processes started inside the ``with`` body inherit one thread each (the environment is
    restored afterwards, so this process keeps its own threads)."""
    saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
    os.environ.update({k: "1" for k in THREAD_VARIABLES})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def thread_budget() -> int:
    """Threads this process may use: ``OMP_NUM_THREADS`` when set (the runner's parallel jobs set
    1), else the CPUs it may run on."""
    value = os.environ.get("OMP_NUM_THREADS", "")
    if value.isdigit() and int(value) > 0:
        return int(value)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def loader_threads() -> int:
    """Threads for one sample's CPU preprocessing (the KD-tree searches of the loader): in the
    main process (``num_workers: 0``: the training step waits for it) torch's thread count; in a
    DataLoader worker the process's :func:`thread_budget` shared among the loader's workers."""
    import torch
    from torch.utils.data import get_worker_info

    info = get_worker_info()
    if info is None:
        return max(1, torch.get_num_threads())
    return max(1, thread_budget() // max(1, info.num_workers))
