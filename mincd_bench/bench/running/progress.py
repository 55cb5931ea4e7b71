"""Progress of runs executing in worker processes (``table --jobs N``), shown by the parent.

A worker's Lightning progress bar and its validation lines would interleave with the other
workers' on one console. Instead each worker process holds a :class:`Reporter` (set by the pool's
initialiser, :func:`init_worker`) that sends small events on a queue:

- ``("progress", run_id, phase, done, total)``: ``phase`` ``train epoch E/N`` or ``test``, ``done``
  of ``total`` steps (train: optimizer steps of the whole training; test: batches), at most
  every :data:`EVERY_S` seconds and at each phase's end;
- ``("line", run_id, text)``: one validation line (``epoch E/N: validation ...``).

The callback is ``bench.harness.ReportProgress``; a worker runs ``bench.launchers.run_in_worker``.
The parent's :class:`PoolDisplay` drains the queue in a thread and keeps one rich progress display:
one bar for the table's runs and one per run in flight, its steps inside the run.
"""

from __future__ import annotations

import queue as queue_mod
import threading
import time
from typing import Any

from rich.markup import escape

EVERY_S = 1.0
_REPORTER: Reporter | None = None


class Reporter:
    """A worker's end of the event queue; ``run_id`` names the run the worker executes now."""

    def __init__(self, events):
        self.events = events
        self.run_id = ""
        self._last = 0.0

    def progress(self, phase: str, done: int, total: int, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last >= EVERY_S:
            self._last = now
            self.events.put(("progress", self.run_id, phase, int(done), int(total)))

    def line(self, text: str) -> None:
        self.events.put(("line", self.run_id, text))


def reporter() -> Reporter | None:
    """This process's reporter (a table's worker), else None (print and show bars as usual)."""
    return _REPORTER


def init_worker(slots, events) -> None:
    """Process-pool initialiser of ``table --jobs N``: one GPU slot (``placement.pin_worker``), the
    libraries quiet (:func:`mincd_bench.quiet.quiet_libraries`), events to the parent."""
    global _REPORTER
    from mincd_bench.bench.running.placement import pin_worker
    from mincd_bench.quiet import quiet_libraries

    pin_worker(slots)
    quiet_libraries(worker=True)
    _REPORTER = Reporter(events)


class PoolDisplay:
    """The parent's side: a thread that moves the workers' events into ``bar`` (a rich Progress),
    one task per run in flight, labelled with ``labels[run_id]``; validation lines are printed
    above the bars, prefixed by the run's label."""

    def __init__(self, bar, events, labels: dict[str, str]):
        self.bar, self.events, self.labels = bar, events, labels
        self.tasks: dict[str, Any] = {}
        self.done: set[str] = set()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._drain, name="pool-progress", daemon=True)

    def __enter__(self) -> PoolDisplay:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                event = self.events.get(timeout=0.2)
            except queue_mod.Empty:
                continue
            except (EOFError, OSError):  # the queue went away with the pool
                return
            self.handle(event)

    def handle(self, event) -> None:
        kind, run_id = event[0], event[1]
        label = self.labels.get(run_id, run_id)
        with self._lock:
            if kind == "line":
                self.bar.console.print(
                    f"  {label}: {event[2]}", markup=False, highlight=False, soft_wrap=True
                )
                return
            if kind != "progress" or run_id in self.done:
                return
            phase, done, total = event[2], event[3], event[4]
            description = escape(f"  {label} · {phase}")  # a variant's [name] is not markup
            if run_id not in self.tasks:
                self.tasks[run_id] = self.bar.add_task(description, total=total or None)
            self.bar.update(
                self.tasks[run_id], description=description, completed=done, total=total or None
            )

    def finished(self, run_id: str) -> None:
        """The run is over: its bar goes (its result line is printed by the caller)."""
        with self._lock:
            self.done.add(run_id)
            task = self.tasks.pop(run_id, None)
            if task is not None:
                self.bar.remove_task(task)
