"""Paired statistics of a method against a control (mincd_bench/metrics/paired.py): a worked McNemar
case with its exact p, the bootstrap interval against scipy's own on fixed data, the verdict, the
seed averaging, reproducibility and the input errors."""

import numpy as np
import pytest
from scipy.stats import bootstrap

from mincd_bench.errors import InputError
from mincd_bench.metrics.paired import (
    N_RESAMPLES,
    bootstrap_interval,
    mcnemar_exact,
    paired_difference,
)


def keyed(values, scene="office"):
    return {(scene, f"{scene}/{k:03d}"): float(v) for k, v in enumerate(values)}


def successes(both, method_only, control_only, neither):
    """Per-pair 0/1 successes of method and control with the given cell counts of the 2 x 2
    table."""
    m = [1] * both + [1] * method_only + [0] * control_only + [0] * neither
    c = [1] * both + [0] * method_only + [1] * control_only + [0] * neither
    return keyed(m), keyed(c)


def test_mcnemar_worked_example_exact_p():
    # b = 9 pairs only the method registers, c = 2 only the control: under H0 b ~ Bin(11, 1/2);
    # two-sided p = 2 P(X <= 2) = 2 (C(11,0) + C(11,1) + C(11,2)) / 2^11 = 2 * 67 / 2048 = 134 /
    # 2048.
    assert mcnemar_exact(9, 2).p == pytest.approx(134 / 2048, rel=1e-12)
    assert mcnemar_exact(2, 9).p == pytest.approx(134 / 2048, rel=1e-12)  # symmetric
    assert mcnemar_exact(0, 0).p == 1.0  # no discordant pair
    assert mcnemar_exact(3, 3).p == 1.0
    assert mcnemar_exact(5, 0).p == pytest.approx(2 / 32, rel=1e-12)  # 2 * (1/2)^5
    with pytest.raises(InputError, match="McNemar: expected discordant counts >= 0"):
        mcnemar_exact(-1, 2)


def test_paired_rr_difference_counts_the_discordant_pairs():
    m, c = successes(both=5, method_only=9, control_only=2, neither=4)  # 20 pairs
    d = paired_difference({0: m}, {0: c}, "RR@0.1", binary=True)
    assert d.delta == pytest.approx(7 / 20, abs=1e-15)
    assert (d.mcnemar.method_only, d.mcnemar.control_only) == (9, 2)
    assert d.mcnemar.p == pytest.approx(134 / 2048, rel=1e-12)
    assert d.per_seed_mcnemar_p == ((0, d.mcnemar.p),)
    assert (
        d.pairs == 20 and d.seeds == (0,) and d.per_seed == ((0, d.delta),) and d.seed_range == 0.0
    )


def test_bootstrap_interval_is_scipys_own_on_fixed_data():
    rng = np.random.default_rng(5)
    control = rng.normal(0.3, 0.1, 40)
    method = control + rng.normal(0.02, 0.05, 40)
    ci = bootstrap_interval(method, control)
    # the paired bootstrap of the mean difference is the one-sample bootstrap of the per-pair
    # differences
    ref = bootstrap(
        (method - control,),
        np.mean,
        method="BCa",
        n_resamples=N_RESAMPLES,
        confidence_level=0.95,
        rng=np.random.default_rng(0),
    )
    assert (ci.low, ci.high, ci.method) == (
        ref.confidence_interval.low,
        ref.confidence_interval.high,
        "BCa",
    )
    assert ci.low == pytest.approx(0.00441884504160864, rel=1e-9)  # as scipy 1.17 gives it
    assert ci.high == pytest.approx(0.03380617424453959, rel=1e-9)
    assert ci.excludes_zero
    again = bootstrap_interval(method, control)  # fixed seed: a rerun prints the same interval
    assert (again.low, again.high) == (ci.low, ci.high)
    other = bootstrap_interval(method, control, seed=1)
    assert (other.low, other.high) != (ci.low, ci.high)


def test_resolved_means_the_interval_excludes_zero():
    rng = np.random.default_rng(0)
    control = rng.uniform(0.1, 0.5, 60)
    noise = rng.normal(0.0, 0.05, 60)
    shifted = paired_difference({0: keyed(control + 0.1 + noise)}, {0: keyed(control)}, "IR")
    assert shifted.resolved and shifted.ci.low > 0
    centred = paired_difference(
        {0: keyed(control + noise - noise.mean())}, {0: keyed(control)}, "IR"
    )
    assert centred.delta == pytest.approx(0.0, abs=1e-15)
    assert not centred.resolved and centred.ci.low < 0 < centred.ci.high


def test_equal_differences_give_a_degenerate_interval():
    ci = bootstrap_interval(np.array([0.5, 0.75, 1.0]), np.array([0.25, 0.5, 0.75]))
    assert (ci.low, ci.high, ci.method) == (0.25, 0.25, "degenerate") and ci.excludes_zero
    m, c = successes(both=3, method_only=0, control_only=0, neither=3)
    same = paired_difference({0: m}, {0: c}, "RR@0.05", binary=True)
    assert (same.delta, same.ci.low, same.ci.high, same.resolved, same.mcnemar.p) == (
        0.0,
        0.0,
        0.0,
        False,
        1.0,
    )


def test_one_discordant_pair_is_not_resolved():
    m, c = successes(both=2, method_only=1, control_only=0, neither=27)
    d = paired_difference({0: m}, {0: c}, "RR@0.1", binary=True)
    assert d.delta == pytest.approx(1 / 30, abs=1e-15)
    assert (d.ci.method, d.ci.low) == ("BCa", 0.0) and d.ci.high == pytest.approx(5 / 30, abs=1e-12)
    assert not d.resolved and d.mcnemar.p == 1.0  # binomtest(1, 1, 0.5): p = 1


def test_seeds_are_averaged_per_pair_and_their_spread_kept():
    c0, c1 = (
        keyed([0.25, 0.5, 0.625, 0.75]),
        keyed([0.375, 0.25, 0.5, 0.875]),
    )  # binary fractions: exact sums
    m0, m1 = (
        keyed([0.375, 0.625, 0.75, 0.875]),
        keyed([0.375, 0.25, 0.5, 0.875]),
    )  # seed 0: +1/8 each; seed 1: 0
    d = paired_difference({0: m0, 1: m1}, {0: c0, 1: c1}, "IR")
    assert d.delta == 0.0625
    assert (d.ci.method, d.ci.low, d.ci.high) == ("degenerate", 0.0625, 0.0625)  # every pair: +1/16
    assert d.per_seed == ((0, 0.125), (1, 0.0)) and d.seed_range == 0.125 and d.seeds == (0, 1)
    # successes: a pair counts for the side its seed-averaged difference favours
    ms = {0: keyed([1, 1, 0, 0]), 1: keyed([1, 0, 0, 1])}
    cs = {0: keyed([0, 1, 1, 0]), 1: keyed([0, 1, 0, 0])}
    r = paired_difference(ms, cs, "RR@0.1", binary=True)  # d per pair: +1, -0.5, -0.5, +0.5
    assert (r.mcnemar.method_only, r.mcnemar.control_only) == (2, 2) and r.mcnemar.p == 1.0
    assert r.delta == 0.125
    assert r.per_seed_mcnemar_p == ((0, 1.0), (1, 1.0))  # seed 0: b=1, c=1; seed 1: b=2, c=1


def test_mismatched_pairs_or_seeds_are_input_errors():
    a, b = keyed([0.1, 0.2, 0.3]), keyed([0.1, 0.2, 0.3, 0.4])
    with pytest.raises(InputError, match="paired comparison of IR: expected the same test pairs"):
        paired_difference({0: a}, {0: b}, "IR")
    with pytest.raises(InputError, match="expected the same test pairs"):
        paired_difference({0: a}, {0: keyed([0.1, 0.2, 0.3], scene="chess")}, "IR")
    with pytest.raises(
        InputError,
        match=r"expected the control's seeds to be the method's \(\[0, 1\]\), found \[0\]",
    ):
        paired_difference({0: a, 1: a}, {0: a}, "IR")
    with pytest.raises(InputError, match="expected at least 2 test pairs, found 1"):
        paired_difference({0: keyed([0.1])}, {0: keyed([0.2])}, "IR")
    with pytest.raises(InputError, match="expected per-pair successes of 0 or 1"):
        paired_difference({0: a}, {0: a}, "RR@0.1", binary=True)
    with pytest.raises(InputError, match="expected finite per-pair values"):
        paired_difference({0: keyed([0.1, float("nan")])}, {0: keyed([0.1, 0.2])}, "IR")
