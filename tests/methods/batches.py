"""The smoke batch the method tests share: two synthetic pairs through the smoke profile's
pyramid."""

from __future__ import annotations

import functools

from mincd_bench.config import load_config
from mincd_bench.data.batch import collate
from mincd_bench.models.pyramid import PyramidTransform, calibrate_neighbor_limits, pyramid_params
from tests.models.test_matr import synthetic_pair


@functools.lru_cache(maxsize=2)
def smoke_batch(inputs="matr"):
    """``(batch, neighbour limits)`` of pairs 0 and 1 of :func:`synthetic_pair` at the smoke
    profile, with ``inputs`` (``model.inputs``: ``matr`` or ``paper``)."""
    cfg = load_config("smoke")
    samples = [synthetic_pair(cfg, s, inputs=inputs) for s in (0, 1)]
    stages, voxel, radius = pyramid_params(cfg.model.point)
    limits = calibrate_neighbor_limits([s.points for s in samples], stages, voxel, radius)
    return collate(
        [PyramidTransform.from_config(cfg.model.point, limits)(s) for s in samples]
    ), limits
