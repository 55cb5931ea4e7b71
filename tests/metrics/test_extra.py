"""A method's own per-pair metrics: mean per scene, then over scenes, NaN skipped at both levels."""

import math

import pytest

from mincd_bench.metrics.extra import ExtraPairMetrics


def test_per_scene_then_mean_with_nan_skipped_each_pair_once():
    acc = ExtraPairMetrics(["a", "b", "c"])
    acc.update("a", {"p": 1.0, "n": 10}, "a/0")
    acc.update("a", {"p": float("nan"), "n": 20}, "a/1")
    acc.update("b", {"p": 0.0, "n": 0}, "b/0")
    acc.update("c", {"p": float("nan"), "n": 6}, "c/0")
    acc.update("a", {"p": 1.0, "n": 10}, "a/0")  # a distributed sampler's repeat: counted once
    per_scene, mean = acc.compute()
    assert per_scene["a"] == {"p": 1.0, "n": 15.0}
    assert per_scene["b"] == {"p": 0.0, "n": 0.0}
    assert math.isnan(per_scene["c"]["p"]) and per_scene["c"]["n"] == 6.0
    assert mean == {"n": 7.0, "p": 0.5}
    assert len(acc) == 5 and ExtraPairMetrics(["a"]).compute() == ({}, {})
    with pytest.raises(KeyError):
        acc.update("a", {"p": 1.0}, "a/2")  # every pair gives the same metric names
    with pytest.raises(KeyError):
        acc.update("z", {"p": 1.0, "n": 1}, "z/0")
