"""Threads and processes: worker processes that are the parallelism get one BLAS/OpenMP thread
each; a process that trains or tests picks its torch thread count from the CPUs free at its start.

The choice (:func:`choose_threads`): the CPUs this process may use (:func:`thread_budget`), less the
cores other processes keep busy, measured over a short window at start (``/proc/stat``; the 1-minute
load average where there is none), rounded, at least one. Two threads on two cores that a
training beside them shares make every step wait for the slower thread; one thread on an idle
2-core machine leaves a core unused. ``$MINCD_TORCH_THREADS`` sets the count instead. Idle OpenMP
threads sleep (``OMP_WAIT_POLICY=PASSIVE``, set by the CLI before torch loads): spinning threads on
an oversubscribed CPU made tiny linear-algebra calls far slower. Both, and what the choice saw, go
into every record's hardware block (:func:`thread_report`).

Freed memory stays with the process (:func:`keep_freed_memory`): glibc's malloc by default returns
the top of its heap to the OS once 128 KiB lie free there and serves blocks above an adaptive
threshold by ``mmap`` of fresh pages, so a training step that frees and allocates the same
tensors again took tens of thousands of page faults (``results/bench/allocator.md``).
``$MINCD_MALLOC=default`` keeps glibc's defaults.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass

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


THREADS_VARIABLE = "MINCD_TORCH_THREADS"
ALLOCATOR_VARIABLE = "MINCD_MALLOC"
MMAP_THRESHOLD = 32 * 2**20  # blocks below it come from the heap (glibc's own ceiling)
TRIM_THRESHOLD = 256 * 2**20  # free memory the heap keeps at its top
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters
_ALLOCATOR: str | None = None


def keep_freed_memory() -> str:
    """Sets glibc's malloc to keep freed memory for reuse (:data:`MMAP_THRESHOLD`,
    :data:`TRIM_THRESHOLD`) once per process, unless ``$MINCD_MALLOC=default``; returns what the
    allocator does, in words (the hardware block's ``allocator``). No numbers change: only where
    the memory comes from."""
    global _ALLOCATOR
    if _ALLOCATOR is None:
        _ALLOCATOR = _set_allocator()
    return _ALLOCATOR


def _set_allocator() -> str:
    if os.environ.get(ALLOCATOR_VARIABLE, "") == "default":
        return f"malloc defaults (${ALLOCATOR_VARIABLE}=default)"
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return "malloc defaults (no mallopt in this C library)"
    if mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) != 1:
        return "malloc defaults (mallopt refused the mmap threshold)"
    if mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) != 1:
        return f"mmap threshold {MMAP_THRESHOLD >> 20} MiB (mallopt refused the trim threshold)"
    return f"mmap threshold {MMAP_THRESHOLD >> 20} MiB, trim threshold {TRIM_THRESHOLD >> 20} MiB"


def _cpu_times() -> tuple[float, float] | None:
    """(busy, total) jiffies of all CPUs from ``/proc/stat`` (None where there is none)."""
    try:
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle + iowait
    return sum(fields) - idle, sum(fields)


def busy_cores(window_s: float = 0.3) -> tuple[float, str]:
    """Cores other processes keep busy now, and how it was measured: this process sleeps through
    the window, so what ``/proc/stat`` counts in it is theirs."""
    first = _cpu_times()
    if first is not None:
        time.sleep(window_s)
        second = _cpu_times()
        if second is not None and second[1] > first[1]:
            share = (second[0] - first[0]) / (second[1] - first[1])
            return share * (os.cpu_count() or 1), f"/proc/stat over {window_s:g} s"
    try:
        return os.getloadavg()[0], "1-minute load average"
    except OSError:
        return 0.0, "not measurable here: taken as 0"


@dataclass(frozen=True)
class ThreadChoice:
    threads: int
    budget: int  # CPUs this process may use (:func:`thread_budget`)
    busy: float | None  # cores busy with other work at start (None: set by the variable)
    measured_by: str


def choose_threads(budget: int | None = None, busy: float | None = None) -> ThreadChoice:
    """The torch thread count for this process (see the module docstring)."""
    budget = thread_budget() if budget is None else budget
    given = os.environ.get(THREADS_VARIABLE, "")
    if given.isdigit() and int(given) > 0:
        return ThreadChoice(int(given), budget, None, f"${THREADS_VARIABLE}")
    how = "given"
    if busy is None:
        busy, how = busy_cores()
    free = (os.cpu_count() or 1) - busy
    return ThreadChoice(max(1, min(budget, int(free + 0.5))), budget, round(busy, 2), how)


_CHOSEN: ThreadChoice | None = None


def apply_threads() -> ThreadChoice:
    """Sets torch's intra-op threads to :func:`choose_threads` once per process (later calls keep
    the first choice: the runs of one process compare on the same threads), and the allocator
    (:func:`keep_freed_memory`)."""
    global _CHOSEN
    import torch

    keep_freed_memory()
    if _CHOSEN is None:
        _CHOSEN = choose_threads()
        torch.set_num_threads(_CHOSEN.threads)
    return _CHOSEN


def thread_report() -> dict:
    """The hardware block's process entries: torch's threads, the OpenMP wait policy, the
    allocator, and the choice that set the threads (absent where nothing chose)."""
    import torch

    report = {
        "torch_threads": torch.get_num_threads(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "(unset)"),
        "allocator": _ALLOCATOR or "malloc defaults (not set in this process)",
    }
    if _CHOSEN is not None:
        report["thread_choice"] = asdict(_CHOSEN)
    return report
