"""Pairwise L2 distances of unit feature vectors, the one formula every matcher and loss uses.

For unit rows ``x_i``, ``y_j``: ``|x_i - y_j|^2 = 2 - 2 x_i . y_j`` (vision3d's
``pairwise_distance(normalized=True)``, which 2D3D-MATR calls). Rounding can make it slightly
negative, so it is clamped below at ``floor``; the L2 distance is ``sqrt(that + eps)``. The sites
keep their own conventions (each result unchanged):

- MATR's coarse matching and coarse circle loss (official): ``floor = 0``, ``eps = 1e-8`` (the
  defaults); its fine circle loss: the squared distance (``squared=True``), or the L2 one when
  ``loss.fine.squared_distance: false``;
- +BPnPNet's Sinkhorn costs: ``floor = 1e-12``, ``eps = 0`` (no gradient where the squared
  distance is below 1e-12).
"""

from __future__ import annotations

import torch
from torch import Tensor


def unit_feature_distances(
    x: Tensor, y: Tensor, *, squared: bool = False, eps: float = 1e-8, floor: float = 0.0
) -> Tensor:
    """``(..., N, M)`` distances between unit rows ``x (..., N, C)`` and ``y (..., M, C)``.

    ``s = max(2 - 2 x y^T, floor)``; returns ``s`` if ``squared`` else ``sqrt(s + eps)``
    (``eps = 0``: ``sqrt(s)``). Differentiable in both inputs.
    """
    sq = (2.0 - 2.0 * x @ y.transpose(-1, -2)).clamp(min=floor)
    if squared:
        return sq
    return torch.sqrt(sq + eps) if eps else torch.sqrt(sq)
