"""Paired statistics of a method against a control on the same test pairs (DESIGN 9).

The unit is a test pair, keyed ``(scene, pair id)``; its value per seed is a per-pair metric
(IR, or the 0/1 success at an RR threshold). A method is compared with the control on exactly the
same pairs and the same seeds (anything else is an InputError: a difference of means over other
pairs is not a paired difference).

- **Seeds** are averaged per pair first: ``d(pair) = mean over seeds of (method - control)``. The
  difference is the mean of ``d`` over the pairs. The spread over seeds is reported beside it: the
  difference each seed gives alone (``per_seed``) and their range.
- **Interval**: a 95 % paired bootstrap of the mean difference (``scipy.stats.bootstrap`` with
  ``paired=True`` on the seed-averaged method and control values, ``N_RESAMPLES`` resamples, the
  bias-corrected and accelerated (BCa) interval, a fixed ``BOOTSTRAP_SEED`` per interval so that a
  rerun gives the same interval). The same bootstrap serves IR and the RR successes (the per-pair
  success differences). Where BCa is undefined (scipy returns NaN: a bootstrap distribution with
  too few distinct values) the percentile interval of the same resamples is given; where every
  pair's difference is the same number the interval is that number (no resample can differ).
  ``ci_method`` says which.
- **McNemar**: the exact test on the discordant pairs, ``scipy.stats.binomtest(b, b + c, 0.5)``
  (two-sided), ``b`` = pairs where only the method succeeds, ``c`` = only the control. With
  several seeds a pair counts for the side its seed-averaged difference favours (a sign test of
  ``d``, which is McNemar's test for one seed); ``per_seed_mcnemar_p`` gives each seed's own.
  No discordant pair: p = 1.
- **Resolved**: the interval excludes 0.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mincd_bench.errors import InputError

CONFIDENCE = 0.95
N_RESAMPLES = 9999
BOOTSTRAP_SEED = 0
PairKey = tuple[str, str]  # (scene, pair id)
SeedValues = Mapping[int, Mapping[PairKey, float]]  # seed -> pair -> value


@dataclass(frozen=True)
class Interval:
    """A confidence interval and how it was obtained (``BCa``, ``percentile`` or ``degenerate``)."""

    low: float
    high: float
    method: str

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0.0 or self.high < 0.0

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0


@dataclass(frozen=True)
class McNemar:
    """The exact McNemar test: ``method_only`` (b) and ``control_only`` (c) discordant pairs,
    p-value."""

    method_only: int
    control_only: int
    p: float


@dataclass(frozen=True)
class PairedDifference:
    """Method minus control on one per-pair metric, seeds averaged per pair (module docstring).

    ``per_seed``: ``(seed, difference of that seed alone)``; ``seed_range``: max - min of those
    (0 for one seed). ``mcnemar`` / ``per_seed_mcnemar_p``: for a 0/1 success metric only.
    """

    metric: str
    delta: float
    ci: Interval
    pairs: int
    seeds: tuple[int, ...]
    per_seed: tuple[tuple[int, float], ...]
    mcnemar: McNemar | None = None
    per_seed_mcnemar_p: tuple[tuple[int, float], ...] = ()

    @property
    def resolved(self) -> bool:
        """The interval excludes 0."""
        return self.ci.excludes_zero

    @property
    def seed_range(self) -> float:
        values = [v for _, v in self.per_seed]
        return max(values) - min(values)


def _mean_difference(x, y, axis=-1):
    return np.mean(np.asarray(x) - np.asarray(y), axis=axis)


def bootstrap_interval(
    method: np.ndarray,
    control: np.ndarray,
    seed: int = BOOTSTRAP_SEED,
    n_resamples: int = N_RESAMPLES,
    confidence: float = CONFIDENCE,
) -> Interval:
    """The paired bootstrap interval of ``mean(method - control)`` (``(P,)`` each, pair-aligned)."""
    from scipy.stats import bootstrap

    method, control = np.asarray(method, dtype=np.float64), np.asarray(control, dtype=np.float64)
    if method.shape != control.shape or method.ndim != 1 or len(method) < 2:
        raise InputError(
            "paired bootstrap",
            f"expected two aligned vectors of at least 2 pairs, found shapes "
            f"{method.shape} and {control.shape}",
        )
    diff = method - control
    if np.all(diff == diff[0]):
        return Interval(float(diff[0]), float(diff[0]), "degenerate")
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # scipy warns when BCa is undefined; the NaN says so, handled below
        res = bootstrap(
            (method, control),
            _mean_difference,
            paired=True,
            vectorized=True,
            method="BCa",
            n_resamples=n_resamples,
            confidence_level=confidence,
            rng=np.random.default_rng(seed),
        )
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if math.isfinite(low) and math.isfinite(high):
        return Interval(low, high, "BCa")
    res = bootstrap(
        (method, control),
        _mean_difference,
        paired=True,
        vectorized=True,
        method="percentile",
        n_resamples=n_resamples,
        confidence_level=confidence,
        rng=np.random.default_rng(seed),
    )
    return Interval(
        float(res.confidence_interval.low), float(res.confidence_interval.high), "percentile"
    )


def mcnemar_exact(method_only: int, control_only: int) -> McNemar:
    """Exact two-sided McNemar test on the discordant pairs (``binomtest(b, b + c, 0.5)``); p = 1
    without any."""
    from scipy.stats import binomtest

    b, c = int(method_only), int(control_only)
    if b < 0 or c < 0:
        raise InputError("McNemar", f"expected discordant counts >= 0, found {b} and {c}")
    p = 1.0 if b + c == 0 else float(binomtest(b, b + c, 0.5, alternative="two-sided").pvalue)
    return McNemar(b, c, p)


def aligned(
    method: SeedValues, control: SeedValues, metric: str
) -> tuple[tuple[int, ...], list[PairKey]]:
    """The seeds and the sorted pair keys both share; an InputError unless they are exactly the
    same."""
    where = f"paired comparison of {metric}"
    seeds = tuple(sorted(method))
    if not seeds:
        raise InputError(where, "expected at least one seed of the method, found none")
    if seeds != tuple(sorted(control)):
        raise InputError(
            where,
            f"expected the control's seeds to be the method's ({list(seeds)}), found "
            f"{sorted(control)}",
        )
    keys = sorted(method[seeds[0]])
    for seed in seeds:
        for side, values in (("method", method), ("control", control)):
            have = set(values[seed])
            if len(have) != len(values[seed]) or have != set(keys):
                only = sorted(have - set(keys))[:3] or sorted(set(keys) - have)[:3]
                raise InputError(
                    where,
                    f"expected the same test pairs for method and control in every seed; "
                    f"the {side} of seed {seed} has {len(have)} pairs, the method of seed "
                    f"{seeds[0]} {len(keys)} (differing, e.g.: {only})",
                )
    if len(keys) < 2:
        raise InputError(where, f"expected at least 2 test pairs, found {len(keys)}")
    return seeds, keys


def paired_difference(
    method: SeedValues,
    control: SeedValues,
    metric: str,
    binary: bool = False,
    seed: int = BOOTSTRAP_SEED,
) -> PairedDifference:
    """Method minus control on ``metric`` (module docstring); ``binary``: 0/1 successes (adds
    McNemar)."""
    seeds, keys = aligned(method, control, metric)
    m = np.array([[float(method[s][k]) for k in keys] for s in seeds])  # (S, P)
    c = np.array([[float(control[s][k]) for k in keys] for s in seeds])
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c))):
        raise InputError(f"paired comparison of {metric}", "expected finite per-pair values")
    if binary and not (np.isin(m, (0.0, 1.0)).all() and np.isin(c, (0.0, 1.0)).all()):
        raise InputError(f"paired comparison of {metric}", "expected per-pair successes of 0 or 1")
    m_avg, c_avg = m.mean(axis=0), c.mean(axis=0)
    diff = m_avg - c_avg
    per_seed = tuple((s, float(np.mean(m[i] - c[i]))) for i, s in enumerate(seeds))
    test, per_seed_p = None, ()
    if binary:
        test = mcnemar_exact(int(np.sum(diff > 0)), int(np.sum(diff < 0)))
        per_seed_p = tuple(
            (
                s,
                mcnemar_exact(
                    int(np.sum((m[i] == 1) & (c[i] == 0))), int(np.sum((m[i] == 0) & (c[i] == 1)))
                ).p,
            )
            for i, s in enumerate(seeds)
        )
    return PairedDifference(
        metric,
        float(np.mean(diff)),
        bootstrap_interval(m_avg, c_avg, seed),
        len(keys),
        seeds,
        per_seed,
        test,
        per_seed_p,
    )
