"""Quality of the learned 3D keypoints (paper Table 5: precision, recall, Avg. Num vs s_th).

The paper: "Precision and recall are computed with respect to the pre-detected 2D keypoints
(pixel threshold is 3)". With the learned set ``A = {p in P : s_p >= s_th}`` (scores of
:func:`mincd_bench.losses.keypoint.keypoint_scores`) and the GT set ``G = {p in P : p visible and
min_q ||q - pi(T_gt p)|| <= r}`` (r = 3 px at 640 wide; visible = depth-consistent under T_gt,
:mod:`mincd_bench.geometry.visibility`, so occluded points are not in G), per pair:

- ``key_precision = |A & G| / |A|`` (NaN when A is empty: the paper's "N/A" at e^-0.1),
- ``key_recall = |A & G| / |G|`` (NaN when G is empty),
- ``key_count = |A|`` (Table 5's "Avg. Num" after averaging over pairs).

This is also how the official demo code reports them (its GT masks are disks around the keypoints).
"""

from __future__ import annotations

import torch
from torch import Tensor


def keypoint_quality(
    scores: Tensor, pixel_distances_sq: Tensor, score_threshold: float | Tensor, radius_px: float
) -> dict[str, float]:
    """``scores (N,)``, ``pixel_distances_sq (N,)`` (px^2 to the nearest 2D keypoint under the GT
    pose, inf when not visible) -> ``{"key_precision", "key_recall", "key_count"}``.
    ``score_threshold``: ``s_th``, or the learned set itself as a bool mask ``(N,)`` (K_P selected
    by a share of the cloud, :func:`mincd_bench.losses.keypoint.select_keypoints`)."""
    with torch.no_grad():
        learned = (
            score_threshold if isinstance(score_threshold, Tensor) else scores >= score_threshold
        )
        gt = pixel_distances_sq <= radius_px * radius_px
        hits = float((learned & gt).sum())
        n_learned, n_gt = float(learned.sum()), float(gt.sum())
    return {
        "key_precision": hits / n_learned if n_learned else float("nan"),
        "key_recall": hits / n_gt if n_gt else float("nan"),
        "key_count": n_learned,
    }
