"""RANSAC-PnP scoring of the evaluated pairs in a worker thread, beside the model's next forward.

A validation or test step runs the model on a batch, then scores each pair (RANSAC-PnP in
OpenCV, which releases the GIL, and a few small numpy steps). :class:`ScoringQueue` hands a batch's
scoring to one worker thread and returns at once, so the model's forward on the next batch runs
while it scores; the batch's results are counted (``finish``) in the main thread, in submission
order, before the next batch's scoring is queued and at :meth:`ScoringQueue.drain`. The scored
values are those of scoring in the step itself (OpenCV's RANSAC draws from its own fixed-seed
generator per call: ``tests/methods/test_base.py``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor


class ScoringQueue:
    """At most one batch scoring in the worker while the caller runs the next forward."""

    def __init__(self) -> None:
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[tuple[Future, Callable]] = deque()

    def submit(self, pairs: Sequence, settings, finish: Callable[[list], object]) -> None:
        """Counts the batch queued before (waiting for it), then queues
        ``[p.score(settings) for p in pairs]``; ``finish(scored)`` runs in the caller's thread when
        this batch is drained."""
        self.drain()
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scoring")
        self._pending.append(
            (self._pool.submit(lambda: [p.score(settings) for p in pairs]), finish)
        )

    def drain(self) -> None:
        """Waits for every queued batch and runs its ``finish``, in order (a worker's exception is
        raised here)."""
        while self._pending:
            future, finish = self._pending.popleft()
            finish(future.result())

    def close(self) -> None:
        """:meth:`drain`, then stops the worker thread."""
        try:
            self.drain()
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
                self._pool = None
