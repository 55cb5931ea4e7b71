"""2D3D-MATR's two-stage matching: mutual top-k patch matching, then mutual top-k pixel-point
matching inside the matched patch pairs. Nothing here carries gradients (indices only).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mincd_bench.geometry.feature_distance import unit_feature_distances


def mutual_topk_mask(
    scores: Tensor,
    k: int,
    largest: bool = True,
    row_masks: Tensor | None = None,
    col_masks: Tensor | None = None,
    threshold: float | None = None,
) -> Tensor:
    """Entries that are among the ``k`` best of their row AND of their column.

    Args:
        scores: ``(..., R, C)``; "best" = largest if ``largest`` else smallest.
        k: clipped to the row/column length.
        row_masks ``(..., R)``, col_masks ``(..., C)``: False entries are excluded before ranking
            (they can neither be selected nor take a top-k slot).
        threshold: if given, also require ``score > threshold`` (largest) / ``< threshold``.

    Returns: ``(..., R, C)`` bool.
    """
    s = scores
    fill = float("-inf") if largest else float("inf")
    if row_masks is not None:
        s = s.masked_fill(~row_masks[..., :, None], fill)
    if col_masks is not None:
        s = s.masked_fill(~col_masks[..., None, :], fill)
    r, c = s.shape[-2:]
    out = torch.zeros_like(s, dtype=torch.bool)
    if r == 0 or c == 0:
        return out
    row_top = s.topk(min(k, c), dim=-1, largest=largest).indices
    col_top = s.topk(min(k, r), dim=-2, largest=largest).indices
    in_row = torch.zeros_like(out).scatter_(-1, row_top, True)
    in_col = torch.zeros_like(out).scatter_(-2, col_top, True)
    out = in_row & in_col
    if row_masks is not None:
        out &= row_masks[..., :, None]
    if col_masks is not None:
        out &= col_masks[..., None, :]
    if threshold is not None:
        out &= (scores > threshold) if largest else (scores < threshold)
    return out


@torch.no_grad()
def coarse_matching(
    img_feats: Tensor,
    pcd_feats: Tensor,
    img_masks: Tensor | None,
    pcd_masks: Tensor | None,
    k: int,
    threshold: float | None,
    min_pairs: int,
) -> tuple[Tensor, Tensor, Tensor]:
    """Mutual top-k patch matching on feature distance (``sqrt(2 - 2 cos + 1e-8)``), with the
    fallback to the best ``min_pairs``.

    Args:
        img_feats ``(P, C)``, pcd_feats ``(M, C)``: unit coarse features.
        img_masks ``(P,)``, pcd_masks ``(M,)``: patches allowed to match (non-empty); None = all.
        k: mutual top-k (smallest distance) on both sides.
        threshold: keep mutual pairs with distance <= threshold; if fewer than
            ``min(min_pairs, #mutual)`` pass, keep instead the ``min(min_pairs, #mutual)`` mutual
            pairs of smallest distance. None = keep every mutual pair.
        min_pairs: see ``threshold``.

    Returns: ``(img_indices (Q,), pcd_indices (Q,), distances (Q,))`` sorted as selected.
    """
    dist = unit_feature_distances(img_feats, pcd_feats)
    mask = mutual_topk_mask(dist, k, largest=False, row_masks=img_masks, col_masks=pcd_masks)
    ii, pp = torch.nonzero(mask, as_tuple=True)
    d = dist[ii, pp]
    if threshold is not None:
        n = min(int(min_pairs), d.numel())
        good = d <= threshold
        if int(good.sum()) < n:
            d, order = d.topk(n, largest=False)
            ii, pp = ii[order], pp[order]
        else:
            ii, pp, d = ii[good], pp[good], d[good]
    return ii, pp, d


@torch.no_grad()
def fine_matching(
    img_feats: Tensor,
    pcd_feats: Tensor,
    img_patch_pixels: Tensor,
    pcd_patch_points: Tensor,
    pcd_patch_masks: Tensor,
    k: int,
    threshold: float,
    img_patch_masks: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Mutual top-k pixel-point matching inside matched patch pairs, on similarity 0.5 (cos + 1).

    Args:
        img_feats: ``(H*W, C)`` unit pixel features; pcd_feats ``(N, C)`` unit point features.
        img_patch_pixels: ``(Q, Ki)`` flat pixel indices of each matched image patch.
        pcd_patch_points: ``(Q, Kc)`` point indices of the matched point patch (padding any value).
        pcd_patch_masks: ``(Q, Kc)`` True for real points.
        k: mutual top-k inside each pair; threshold: similarity must exceed it.
        img_patch_masks: ``(Q, Ki)`` pixels allowed to match (None = all, as official).

    Returns: unique ``(pixel_indices (K,), point_indices (K,))`` (flat pixel, point index),
    sorted by ``pixel * N + point``.
    """
    n = pcd_feats.shape[0]
    fi = img_feats[img_patch_pixels]  # (Q, Ki, C)
    fp = pcd_feats[pcd_patch_points.clamp(max=n - 1)]  # (Q, Kc, C)
    sim = 0.5 * (fi @ fp.transpose(-1, -2) + 1.0)
    mask = mutual_topk_mask(
        sim,
        k,
        largest=True,
        row_masks=img_patch_masks,
        col_masks=pcd_patch_masks,
        threshold=threshold,
    )
    q, r, c = torch.nonzero(mask, as_tuple=True)
    key = torch.unique(img_patch_pixels[q, r] * n + pcd_patch_points[q, c])
    return torch.div(key, n, rounding_mode="floor"), key % n
