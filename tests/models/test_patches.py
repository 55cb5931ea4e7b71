import numpy as np
import pytest
import torch

from mincd_bench.errors import InputError
from mincd_bench.models.patches import point_to_node_partition


def _brute(points, nodes, max_points):
    d = np.linalg.norm(
        points[:, None].astype(np.float64) - nodes[None].astype(np.float64), axis=-1
    )  # (N, M)
    owner = d.argmin(1)
    members = []
    for j in range(len(nodes)):
        mine = np.flatnonzero(owner == j)
        members.append(mine[np.argsort(d[mine, j], kind="stable")][:max_points])
    return owner, members


@pytest.mark.parametrize("max_points", [128, 6])
def test_partition_matches_brute_force(max_points):
    rng = np.random.default_rng(0)
    points = rng.random((500, 3)).astype(np.float32)
    nodes = np.concatenate([rng.random((30, 3)), [[5.0, 5.0, 5.0]]]).astype(
        np.float32
    )  # the last gets nothing
    idx, mask, p2n = point_to_node_partition(
        torch.from_numpy(points), torch.from_numpy(nodes), max_points
    )
    owner, members = _brute(points, nodes, max_points)
    np.testing.assert_array_equal(p2n.numpy(), owner)
    assert idx.dtype == torch.int64 and mask.dtype == torch.bool
    assert idx.shape == (len(nodes), min(max_points, max(len(m) for m in members)))
    for j, mine in enumerate(members):
        row = idx[j].numpy()
        np.testing.assert_array_equal(row[: len(mine)], mine)  # closest first
        assert (row[len(mine) :] == len(points)).all()  # padded with N
        np.testing.assert_array_equal(mask[j].numpy(), row < len(points))
    assert not mask[-1].any()
    if max_points == 6:
        assert mask.sum() < len(points)  # the cap dropped the farthest members


def test_partition_chunked_and_bad_input():
    from mincd_bench.models.patches import nearest_node

    rng = np.random.default_rng(1)
    points = torch.from_numpy(rng.random((300, 3)))
    nodes = torch.from_numpy(rng.random((17, 3)))
    a, da = nearest_node(points, nodes)
    b, db = nearest_node(points, nodes, chunk_elements=40)
    assert torch.equal(a, b) and torch.equal(da, db)
    with pytest.raises(InputError, match="nodes"):
        point_to_node_partition(points, nodes[:0])
    with pytest.raises(InputError, match="points"):
        point_to_node_partition(points[:, :2], nodes)


def _nearest_node_reference(points, nodes, chunk_elements=1 << 22):
    """The previous ``nearest_node`` (one (c, M, 3) difference summed over its last axis),
    frozen."""
    rows = max(1, chunk_elements // max(1, nodes.shape[0]))
    index, dist = [], []
    for start in range(0, points.shape[0], rows):
        sq = (points[start : start + rows, None, :] - nodes[None]).pow(2).sum(-1)
        d, i = sq.min(1)
        index.append(i)
        dist.append(d)
    return torch.cat(index), torch.cat(dist)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("chunk", [1 << 22, 500])
def test_nearest_node_per_coordinate_is_bitwise_the_reference(dtype, chunk):
    from mincd_bench.models.patches import nearest_node

    g = torch.Generator().manual_seed(2)
    points = (torch.rand(3000, 3, generator=g, dtype=torch.float64) * 4 - 2).to(dtype)
    nodes = (torch.rand(97, 3, generator=g, dtype=torch.float64) * 4 - 2).to(dtype)
    nodes[5] = nodes[4]  # a tie: the lower index wins in both
    got, ref = nearest_node(points, nodes, chunk), _nearest_node_reference(points, nodes, chunk)
    assert torch.equal(got[0], ref[0]) and torch.equal(got[1], ref[1])
    assert got[1].dtype == dtype and not (got[0] == 5).any()


def _partition_reference(points, nodes, max_points=128):
    """The previous ``point_to_node_partition`` (boolean-mask gathers into the table), frozen."""
    from mincd_bench.models.patches import nearest_node

    n, m = points.shape[0], nodes.shape[0]
    point_to_node, sq = nearest_node(points, nodes.to(points.dtype))
    by_dist = torch.sort(sq, stable=True)[1]
    order = by_dist[torch.sort(point_to_node[by_dist], stable=True)[1]]
    sizes = torch.bincount(point_to_node, minlength=m)
    starts = torch.cumsum(sizes, 0) - sizes
    node_sorted = point_to_node[order]
    rank = torch.arange(n, device=points.device) - starts[node_sorted]
    k = int(min(max_points, int(sizes.max())))
    keep = rank < k
    node_knn_indices = torch.full((m, k), n, dtype=torch.long, device=points.device)
    node_knn_indices[node_sorted[keep], rank[keep]] = order[keep]
    return node_knn_indices, node_knn_indices < n, point_to_node


@pytest.mark.parametrize("max_points", [128, 9, 1])
def test_partition_by_scatter_is_the_reference(max_points):
    g = torch.Generator().manual_seed(3)
    points = torch.rand(2000, 3, generator=g)
    points[:40] = points[40:80]  # duplicate points: equal distances, ties broken by index
    nodes = torch.cat(
        [torch.rand(60, 3, generator=g), torch.full((1, 3), 7.0)]
    )  # the last gets none
    got, ref = (
        point_to_node_partition(points, nodes, max_points),
        _partition_reference(points, nodes, max_points),
    )
    for a, b in zip(got, ref, strict=True):
        assert a.dtype == b.dtype and torch.equal(a, b)
