"""How long a run that a table would execute takes here, from the timings of the records this
results root already holds: the median over records of the same method and profile of their
training, its preparation and their test (a training reused by a record still took its time once).
A run with no such record has no estimate; the dry run says how many.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from dataclasses import dataclass

from mincd_bench.bench.reporting.records import RunRecord, RunSpec


def run_seconds(record: RunRecord) -> float:
    t = record.timings
    return sum(float(v) for v in (t.train_s, t.prepare_s, t.test_s) if v is not None)


@dataclass(frozen=True)
class Estimates:
    """Seconds per (method, profile): the median over that method's and profile's records."""

    seconds: dict[tuple[str, str], float]

    @classmethod
    def of(cls, records: Iterable[RunRecord]) -> Estimates:
        by: dict[tuple[str, str], list[float]] = {}
        for r in records:
            by.setdefault((r.spec.method, r.spec.profile), []).append(run_seconds(r))
        return cls({k: statistics.median(v) for k, v in by.items()})

    def seconds_of(self, spec: RunSpec) -> float | None:
        return self.seconds.get((spec.method, spec.profile))

    def total(self, specs: Iterable[RunSpec]) -> tuple[float, int]:
        """(seconds of the specs with an estimate, how many have none)."""
        known = [self.seconds_of(s) for s in specs]
        return sum(s for s in known if s is not None), sum(s is None for s in known)
