"""Validation/test scoring in a worker thread (mincd_bench.metrics.scoring): the same per-pair
values, counted in the same order, as scoring in the step."""

import dataclasses
import threading

import numpy as np
import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.methods.base import MatrMethod
from mincd_bench.metrics.correspondences import PairCorrespondences
from mincd_bench.metrics.protocol import RegistrationMetrics
from mincd_bench.metrics.scoring import ScoringQueue
from tests.methods.batches import smoke_batch


def _rows(metric):
    return [dataclasses.astuple(p) for p in metric.pairs()]


def _gt_matches(outputs, batch):
    """Each output's matches replaced by the batch's GT pairs, a third of them turned into
    outliers."""
    out = []
    for i, o in enumerate(outputs):
        pixels, idx = batch.corr_pixels[i].clone(), batch.corr_indices[i]
        g = torch.Generator().manual_seed(i)
        bad = torch.arange(len(idx)) % 3 == 0
        pixels[bad] = pixels[bad][torch.randperm(int(bad.sum()), generator=g)]
        points = batch.points[i]
        out.append(
            dataclasses.replace(
                o,
                corr_pixels=pixels.to(points.dtype),
                corr_points=points[idx],
                corr_scores=torch.ones(len(idx)),
            )
        )
    return out


def test_overlapped_scoring_counts_the_same_pairs_in_order(monkeypatch):
    batch, limits = smoke_batch()
    second = dataclasses.replace(
        batch, pair_id=[p + "-b" for p in batch.pair_id]
    )  # counted as other pairs
    torch.manual_seed(0)
    model = MatrMethod(
        load_config("smoke", ["eval.ransac_iterations=300"]).to_dict(), neighbor_limits=limits
    ).eval()
    forward = model.forward
    monkeypatch.setattr(model, "forward", lambda b: _gt_matches(forward(b), b))
    threads = []
    score = PairCorrespondences.score

    def spy(self, settings):
        threads.append(threading.current_thread().name)
        return score(self, settings)

    monkeypatch.setattr(PairCorrespondences, "score", spy)
    in_step, keep_a = RegistrationMetrics(["box"]), []
    with torch.inference_mode():
        for b in (batch, second):
            assert len(model._evaluate(b, in_step, keep=keep_a)) == 2
    assert set(threads) == {threading.current_thread().name}
    threads.clear()
    queued, keep_b, queue = RegistrationMetrics(["box"]), [], ScoringQueue()
    with torch.inference_mode():
        assert model._evaluate(batch, queued, keep=keep_b, queue=queue) is None
        assert (
            len(queued.pairs()) == 0
        )  # the first batch is still scoring (or waiting to be counted)
        model._evaluate(second, queued, keep=keep_b, queue=queue)
        assert len(queued.pairs()) == 2  # the batch before, counted when the next one was queued
    queue.close()
    assert threads and all(t.startswith("scoring") for t in threads)
    a, b = _rows(in_step), _rows(queued)
    assert len(a) == len(b) == 4 and [r[:3] for r in a] == [r[:3] for r in b]
    np.testing.assert_array_equal(
        np.array([r[3:] for r in a]), np.array([r[3:] for r in b])
    )  # NaN == NaN here
    assert all(
        r[2] >= 20 and np.isfinite(r[5]) for r in a
    )  # RANSAC ran and found a pose on every pair
    for pa, pb in zip(keep_a, keep_b, strict=False):
        assert pa.pair_id == pb.pair_id
        np.testing.assert_array_equal(pa.estimate, pb.estimate)


def test_a_worker_error_is_raised_when_drained():
    class Bad:
        def score(self, settings):
            raise ValueError("boom")

    queue = ScoringQueue()
    queue.submit([Bad()], None, lambda scored: None)
    with pytest.raises(ValueError, match="boom"):
        queue.close()
