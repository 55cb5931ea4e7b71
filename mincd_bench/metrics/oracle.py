"""The oracle evaluator (``--method oracle``): GT correspondences with controlled pixel noise and
outliers.

No model and no training (not a MATR variant): the protocol scores perturbed GT. It proves
the metric protocol (exact GT correspondences must give IR = 1 and RR = 1) and is the leaderboard's
upper bound. The correspondences are the GT pixel-point pairs of the DataModule
(mutual nearest neighbours, DESIGN 4), pixels plus ``N(0, noise_px^2)`` noise; a share ``outliers``
of them get a uniform random pixel instead.
"""

from __future__ import annotations

import numpy as np
import torch

from mincd_bench.data.batch import PairSample
from mincd_bench.metrics.correspondences import PairCorrespondences, ScoreSettings
from mincd_bench.metrics.registration import PairMetrics


class Oracle:
    """Scores perturbed GT correspondences of each test pair (no training)."""

    def __init__(self, cfg, seed: int = 0):
        self.cfg = cfg
        self.noise_px = float(cfg.oracle.noise_px)
        self.outliers = float(cfg.oracle.outliers)
        self.seed = seed

    def correspondences(self, sample: PairSample, index: int) -> tuple[np.ndarray, np.ndarray]:
        """``(points (M, 3), pixels (M, 2))`` for one pair; deterministic in ``(seed, index)``."""
        if self.noise_px < 0 or not 0 <= self.outliers <= 1:
            raise ValueError("noise_px must be >= 0 and outliers in [0, 1]")
        rng = np.random.default_rng([self.seed, index])
        points = sample.points[sample.corr_indices].double().numpy()
        pixels = sample.corr_pixels.double().numpy()
        if self.noise_px > 0:
            pixels = pixels + rng.normal(0.0, self.noise_px, pixels.shape)
        bad = rng.random(len(pixels)) < self.outliers
        h, w = sample.depth.shape
        pixels[bad] = rng.uniform([0, 0], [w - 1, h - 1], (int(bad.sum()), 2))
        return points, pixels

    @torch.no_grad()
    def evaluate(
        self, dataset, progress=None, keep: list[PairCorrespondences] | None = None
    ) -> list[PairMetrics]:
        """Per-pair metrics over a :class:`~mincd_bench.data.pairs.PairDataset`; ``keep`` gets what
        each pair was scored from (saved beside the record, as a learned method's test)."""
        settings = ScoreSettings.from_eval(self.cfg.eval)
        results = []
        for i in range(len(dataset)):
            sample = dataset[i]
            points, pixels = self.correspondences(sample, i)
            pair = PairCorrespondences.capture(
                points,
                pixels,
                None,
                sample.points,
                sample.depth,
                sample.image_u8,
                sample.intrinsics,
                sample.cloud_to_camera,
                pair_id=sample.pair_id,
                scene=sample.scene,
                dataset=sample.dataset,
            )
            pm = pair.score(settings)
            if keep is not None:
                keep.append(pair)
            results.append(pm)
            if progress is not None:
                progress(i + 1, len(dataset))
        return results
