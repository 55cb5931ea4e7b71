"""Paired timing ratios with bootstrap intervals (mincd_bench.bench.reporting.paired)."""

import numpy as np
import pytest

from mincd_bench.bench.reporting.paired import MIN_PAIRS, paired_ratio
from mincd_bench.errors import InputError


def test_exact_ratio_has_a_point_interval():
    b = np.linspace(1.0, 2.0, 12)
    r = paired_ratio(2.0 * b, b)
    assert r.ratio == pytest.approx(2.0, abs=1e-15)
    assert r.low == pytest.approx(2.0, abs=1e-15) and r.high == pytest.approx(2.0, abs=1e-15)
    assert r.median_of_ratios == pytest.approx(2.0, abs=1e-15)
    assert r.pairs == 12
    assert r.verdict(2.1) == "met"
    assert r.verdict(1.9) == "not met"
    assert r.text() == "x2.00 [2.00, 2.00]"


def test_noisy_ratio_is_met_only_within_noise():
    b = np.ones(10)
    a = np.array([0.5, 1.5] * 5)
    r = paired_ratio(a, b, seed=3)
    assert r.ratio == 1.0
    assert r.low < 0.9 and r.high > 1.1  # the resampled medians range over 0.5 ... 1.5
    assert r.verdict(1.1) == "met within noise"
    assert r.verdict(0.9) == "missed within noise"
    # the interval resamples step indices: pairs move together, so a shared slowdown cancels
    shared = np.array([1.0, 5.0] * 5)
    rp = paired_ratio(1.2 * shared, shared)
    assert (rp.low, rp.ratio, rp.high) == pytest.approx((1.2, 1.2, 1.2), abs=1e-12)


def test_too_few_pairs_give_no_interval():
    r = paired_ratio([2.0] * (MIN_PAIRS - 1), [1.0] * (MIN_PAIRS - 1))
    assert r.ratio == 2.0 and r.low is None and r.high is None
    assert r.verdict(3.0) == "unresolved"
    assert r.text() == f"x2.00 [n < {MIN_PAIRS}]"


def test_bad_input():
    with pytest.raises(InputError):
        paired_ratio([1.0, 2.0], [1.0])
    with pytest.raises(InputError):
        paired_ratio([1.0, -2.0], [1.0, 1.0])
