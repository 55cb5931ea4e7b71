"""Matching against brute-force references: mutual top-k, coarse fallback, fine matching in patch
pairs."""

from __future__ import annotations

import itertools

import pytest
import torch
import torch.nn.functional as F

from mincd_bench.geometry.feature_distance import unit_feature_distances
from mincd_bench.models.matching import coarse_matching, fine_matching, mutual_topk_mask


def _brute_mutual(s, k, largest, rows=None, cols=None, thr=None):
    r, c = s.shape
    rows = [True] * r if rows is None else rows.tolist()
    cols = [True] * c if cols is None else cols.tolist()
    better = (lambda a, b: a > b) if largest else (lambda a, b: a < b)
    out = torch.zeros(r, c, dtype=torch.bool)
    for i, j in itertools.product(range(r), range(c)):
        if not (rows[i] and cols[j]):
            continue
        rank_row = sum(better(s[i, jj], s[i, j]) for jj in range(c) if cols[jj])
        rank_col = sum(better(s[ii, j], s[i, j]) for ii in range(r) if rows[ii])
        ok = rank_row < k and rank_col < k
        if thr is not None:
            ok = ok and (s[i, j] > thr if largest else s[i, j] < thr)
        out[i, j] = ok
    return out


@pytest.mark.parametrize(
    "seed,k,largest", [(0, 1, True), (1, 2, True), (2, 3, False), (3, 5, False), (4, 9, True)]
)
def test_mutual_topk_matches_brute_force(seed, k, largest):
    g = torch.Generator().manual_seed(seed)
    s = torch.rand(7, 6, generator=g, dtype=torch.float64)
    rows = torch.rand(7, generator=g) > 0.25
    cols = torch.rand(6, generator=g) > 0.25
    thr = 0.4 if largest else 0.6
    assert torch.equal(mutual_topk_mask(s, k, largest), _brute_mutual(s, k, largest))
    assert torch.equal(
        mutual_topk_mask(s, k, largest, rows, cols, thr),
        _brute_mutual(s, k, largest, rows, cols, thr),
    )
    batched = torch.stack([s, s.flip(0)])
    got = mutual_topk_mask(batched, k, largest)
    assert torch.equal(got[1], _brute_mutual(s.flip(0), k, largest))


def test_mutual_top1_is_mutual_nearest_neighbour():
    s = torch.tensor([[0.9, 0.8, 0.1], [0.95, 0.2, 0.3], [0.1, 0.7, 0.6]])
    # row 0 -> col 0 but col 0 -> row 1; row 2 -> col 1 but col 1 -> row 0 (0.8 > 0.7)
    assert torch.nonzero(mutual_topk_mask(s, 1)).tolist() == [[1, 0]]


def _unit(g, n, c):
    return F.normalize(torch.randn(n, c, generator=g, dtype=torch.float64), dim=1)


def test_coarse_matching_threshold_and_fallback():
    g = torch.Generator().manual_seed(5)
    img, pcd = _unit(g, 12, 4), _unit(g, 9, 4)
    img_m = torch.rand(12, generator=g) > 0.2
    pcd_m = torch.rand(9, generator=g) > 0.2
    dist = unit_feature_distances(img, pcd)
    mutual = _brute_mutual(dist, 3, False, img_m, pcd_m)
    ii, pp = torch.nonzero(mutual, as_tuple=True)
    d = dist[ii, pp]
    n_mutual = len(d)
    assert n_mutual > 6
    # loose threshold: every mutual pair passes and is kept
    a, b, s = coarse_matching(img, pcd, img_m, pcd_m, 3, 10.0, 4)
    assert sorted(zip(a.tolist(), b.tolist(), strict=False)) == sorted(
        zip(ii.tolist(), pp.tolist(), strict=False)
    )
    torch.testing.assert_close(s, dist[a, b])
    # threshold between: more than min_pairs pass -> exactly those passing
    thr = float(d.sort().values[5])
    a, b, s = coarse_matching(img, pcd, img_m, pcd_m, 3, thr, 4)
    assert sorted(zip(a.tolist(), b.tolist(), strict=False)) == sorted(
        (int(i), int(p)) for i, p, x in zip(ii, pp, d, strict=False) if x <= thr
    )
    # strict threshold: fallback to the min_pairs best mutual pairs
    a, b, s = coarse_matching(img, pcd, img_m, pcd_m, 3, 0.0, 4)
    best = d.argsort()[:4]
    assert sorted(zip(a.tolist(), b.tolist(), strict=False)) == sorted(
        zip(ii[best].tolist(), pp[best].tolist(), strict=False)
    )
    # fallback asks for more than exist: all mutual pairs
    a, _, _ = coarse_matching(img, pcd, img_m, pcd_m, 3, 0.0, 1000)
    assert len(a) == n_mutual
    # masked patches never match; no threshold = all mutual pairs
    a, b, _ = coarse_matching(img, pcd, img_m, pcd_m, 3, None, 4)
    assert img_m[a].all() and pcd_m[b].all() and len(a) == n_mutual


def test_fine_matching_matches_brute_force():
    g = torch.Generator().manual_seed(7)
    hw, n, c = 40, 25, 8
    img_f, pcd_f = _unit(g, hw, c), _unit(g, n, c)
    # pull some points towards pixels so that matches exceed the threshold
    pcd_f[:10] = F.normalize(img_f[:10] + 0.3 * pcd_f[:10], dim=1)
    img_patches = torch.stack([torch.randperm(hw, generator=g)[:6] for _ in range(5)])
    img_patches[0, :3] = torch.arange(3)
    pcd_patches = torch.stack([torch.randperm(n, generator=g)[:4] for _ in range(5)])
    pcd_patches[0, :3] = torch.arange(3)
    pcd_masks = torch.rand(5, 4, generator=g) > 0.2
    pcd_masks[0, :3] = True
    pcd_patches[~pcd_masks] = n  # padding
    for k, thr in [(1, 0.75), (2, 0.6), (3, 0.5)]:
        pix, pts = fine_matching(img_f, pcd_f, img_patches, pcd_patches, pcd_masks, k, thr)
        want = set()
        for q in range(5):
            sim = 0.5 * (img_f[img_patches[q]] @ pcd_f[pcd_patches[q].clamp(max=n - 1)].t() + 1)
            m = _brute_mutual(sim, k, True, None, pcd_masks[q], thr)
            want |= {
                (int(img_patches[q, r]), int(pcd_patches[q, col]))
                for r, col in torch.nonzero(m).tolist()
            }
        assert set(zip(pix.tolist(), pts.tolist(), strict=False)) == want
        assert len(pix) == len(want)  # duplicates removed
        assert (pts < n).all()
    assert len(want) > 0
