"""Worker processes that are the parallelism: each gets one BLAS/OpenMP thread."""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Iterator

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
