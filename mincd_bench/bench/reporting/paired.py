"""Ratios of paired timings with bootstrap intervals, and the verdict of a ratio against a target.

A benchmark that interleaves configurations runs each on the same step (the same batch, the same
moment of the machine's load): step ``k`` of configuration A and step ``k`` of configuration B are a
pair. The ratio reported is ``median(a) / median(b)``; its interval resamples the pairs (step
indices, with replacement, so the pairing is kept) and takes the percentiles of the resampled
ratios.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from mincd_bench.errors import InputError

# below this many pairs an interval is not reported (a bootstrap of 1-4 values says nothing)
MIN_PAIRS = 5


@dataclass(frozen=True)
class PairedRatio:
    """``ratio = median(a) / median(b)`` over ``pairs`` paired steps; ``low``/``high``: the
    bootstrap percentile interval at ``level`` (None below :data:`MIN_PAIRS` pairs);
    ``median_of_ratios``: the median of the per-step ratios ``a_k / b_k``."""

    ratio: float
    low: float | None
    high: float | None
    level: float
    pairs: int
    resamples: int
    median_of_ratios: float

    def to_dict(self) -> dict:
        return asdict(self)

    def verdict(self, target: float) -> str:
        """Against an upper bound ``target`` on the ratio: ``met`` (the whole interval at or below
        it), ``not met`` (the whole interval above it), ``met within noise`` (point at or below,
        interval across), ``missed within noise`` (point above, interval across), or ``unresolved``
        (no interval)."""
        if self.low is None or self.high is None:
            return "unresolved"
        if self.high <= target:
            return "met"
        if self.low > target:
            return "not met"
        return "met within noise" if self.ratio <= target else "missed within noise"

    def text(self) -> str:
        """``x1.23 [1.10, 1.31]`` (or ``x1.23 [n < 5]`` without an interval)."""
        if self.low is None:
            return f"x{self.ratio:.2f} [n < {MIN_PAIRS}]"
        return f"x{self.ratio:.2f} [{self.low:.2f}, {self.high:.2f}]"


def paired_ratio(a, b, *, level: float = 0.95, resamples: int = 4000, seed: int = 0) -> PairedRatio:
    """:class:`PairedRatio` of the paired samples ``a`` and ``b`` (same length, positive)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape or a.size == 0:
        raise InputError(
            "bench.paired.paired_ratio",
            f"two 1-D samples of one length, got {a.shape} and {b.shape}",
        )
    if not (np.all(a > 0) and np.all(b > 0) and np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError("bench.paired.paired_ratio", "positive finite timings")
    if not 0 < level < 1:
        raise InputError("bench.paired.paired_ratio", f"level in (0, 1), got {level}")
    ratio = float(np.median(a) / np.median(b))
    per_step = float(np.median(a / b))
    if a.size < MIN_PAIRS:
        return PairedRatio(ratio, None, None, level, int(a.size), 0, per_step)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(resamples, a.size))
    boot = np.median(a[idx], axis=1) / np.median(b[idx], axis=1)
    low, high = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return PairedRatio(ratio, float(low), float(high), level, int(a.size), resamples, per_step)
