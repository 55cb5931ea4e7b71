"""A dry run's time estimates: the median timings of the results root's records of the same method
and profile."""

from __future__ import annotations

from dataclasses import replace

from mincd_bench.bench.reporting.estimates import Estimates
from mincd_bench.bench.reporting.records import RunSpec, Timings
from mincd_bench.bench.runner import _estimated
from tests.bench.fakes import fake_record


def _timed(method, seed, train_s, test_s, profile="cpu"):
    spec = RunSpec(method, ("office",), (), "synthetic", profile, seed)
    return replace(
        fake_record(spec), timings=Timings(test_s=test_s, prepare_s=1.0, train_s=train_s)
    )


def test_the_median_of_the_same_method_and_profile():
    est = Estimates.of(
        [
            _timed("matr", 0, 1500.0, 400.0),
            _timed("matr", 1, 1800.0, 200.0),
            _timed("matr", 2, 9000.0, 300.0),  # a loaded machine: the median leaves it out
            _timed("mincd", 0, 1400.0, 100.0),
            _timed("mincd", 0, 10.0, 1.0, profile="smoke"),
        ]
    )
    chess = [RunSpec(m, ("chess",), (), "synthetic", "cpu") for m in ("matr", "mincd", "bpnp")]
    assert [est.seconds_of(s) for s in chess] == [2001.0, 1501.0, None]
    assert est.total(chess) == (3502.0, 1)
    assert _estimated(est, chess) == (
        "(about 1.0 h here for 2, from the timings of this results root's records of the same "
        "method and profile; 1 without one)"
    )
    assert _estimated(est, chess[2:]) == (
        "(no estimate: this results root holds no record of the same method and profile)"
    )
