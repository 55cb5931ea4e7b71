"""Point patches: the nearest-node partition of a cloud around its coarse nodes (GeoTransformer /
2D3D-MATR ``point_to_node_partition``), in plain torch, chunked (no ``(M, N)`` matrix kept)."""

from __future__ import annotations

import torch
from torch import Tensor

from mincd_bench.errors import InputError


@torch.no_grad()
def nearest_node(
    points: Tensor, nodes: Tensor, chunk_elements: int = 1 << 22
) -> tuple[Tensor, Tensor]:
    """``(point_to_node (N,) int64, squared distance (N,))``: each point's nearest node (ties:
    lowest index)."""
    rows = max(1, chunk_elements // max(1, nodes.shape[0]))
    index, dist = [], []
    nodes_t = nodes.t()
    for start in range(0, points.shape[0], rows):
        p = points[start : start + rows]
        # |p - n|^2 one coordinate at a time, ((dx^2 + dy^2) + dz^2) as the sum over the last axis
        # of (p - n)^2 adds them (bit for bit), without the (c, M, 3) temporary
        sq = (p[:, 0:1] - nodes_t[0]).square_()
        sq += (p[:, 1:2] - nodes_t[1]).square_()
        sq += (p[:, 2:3] - nodes_t[2]).square_()  # (c, M)
        d, i = sq.min(1)
        index.append(i)
        dist.append(d)
    if len(index) == 1:
        return index[0], dist[0]
    return torch.cat(index), torch.cat(dist)


@torch.no_grad()
def point_to_node_partition(
    points: Tensor, nodes: Tensor, max_points: int = 128
) -> tuple[Tensor, Tensor, Tensor]:
    """Each point goes to its nearest node; each node keeps at most ``max_points`` of its points,
    closest first (ties: lower point index first).

    Args:
        points: ``(N, 3)`` fine points (level 0).
        nodes: ``(M, 3)`` coarse nodes (last pyramid level).
        max_points: patch size cap (128 in the paper).

    Returns:
        node_knn_indices: ``(M, K)`` int64 point indices per node, padded with ``N``;
            ``K = min(max_points, largest node size)`` as in the official code.
        node_knn_masks: ``(M, K)`` bool, True where the entry is a real point.
        point_to_node: ``(N,)`` int64 nearest node of every point (node sizes before the cap:
            ``torch.bincount(point_to_node, minlength=M)``; nodes with none have an all-False row).
    """
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise InputError(
            "point_to_node_partition: points", f"expected (N >= 1, 3), found {tuple(points.shape)}"
        )
    if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] == 0:
        raise InputError(
            "point_to_node_partition: nodes", f"expected (M >= 1, 3), found {tuple(nodes.shape)}"
        )
    if max_points < 1:
        raise InputError(
            "point_to_node_partition: max_points", f"expected >= 1, found {max_points}"
        )
    n, m = points.shape[0], nodes.shape[0]
    point_to_node, sq = nearest_node(points, nodes.to(points.dtype))
    by_dist = torch.sort(sq, stable=True)[1]
    order = by_dist[
        torch.sort(point_to_node[by_dist], stable=True)[1]
    ]  # by node, then distance, then index
    sizes = torch.bincount(point_to_node, minlength=m)
    starts = torch.cumsum(sizes, 0) - sizes
    node_sorted = point_to_node[order]
    rank = torch.arange(n, device=points.device) - starts[node_sorted]
    k = int(min(max_points, int(sizes.max())))  # the output's width: the one size read back
    # scatter with static shapes (no boolean-mask gathers): a point beyond its node's first k goes
    # to a dump slot past the (m, k) table
    slot = torch.where(rank < k, node_sorted * k + rank, m * k)
    table = torch.full((m * k + 1,), n, dtype=torch.long, device=points.device).scatter_(
        0, slot, order
    )
    node_knn_indices = table[: m * k].view(m, k)
    return node_knn_indices, node_knn_indices < n, point_to_node
