"""Image patches: config validation, partition layout, GT patch overlaps."""

from __future__ import annotations

import itertools

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import backproject, project
from mincd_bench.models.image_patches import (
    ImagePatchGrid,
    check_patch_config,
    flat_to_pixels,
    patch_overlaps,
    patch_pixel_indices,
)


@pytest.mark.parametrize("profile", ["smoke", "cpu", "paper"])
def test_profiles_are_consistent(profile):
    cfg = load_config(profile)
    m = cfg.model
    scales = check_patch_config(
        cfg.data.image_size,
        m.transformer.image_tokens,
        m.matching.patch_scales,
        m.matching.patch_pixel_stride,
    )
    assert scales[0] == tuple(m.transformer.image_tokens)


def test_paper_grid_has_1008_patches():
    grid = ImagePatchGrid.build(480, 640, [(24, 32), (12, 16), (6, 8)], stride=2)
    assert grid.num_patches == 1008 and grid.offsets == [0, 768, 960]
    assert [tuple(i.shape) for i in grid.pixel_indices] == [(768, 100), (192, 400), (48, 1600)]


@pytest.mark.parametrize(
    "size,tokens,scales,match",
    [
        ((120, 160), (12, 16), [(12, 16), (6, 8), (2, 4)], "halving"),
        ((120, 160), (12, 16), [(12, 15)], "must equal"),
        ((100, 160), (12, 16), [(12, 16)], "not divisible"),
        ((48, 64), (6, 8), [(6, 8), (3, 4), (2, 2), (1, 1)], None),
        ((48, 64), (6, 8), [], "non-empty"),
    ],
)
def test_check_patch_config(size, tokens, scales, match):
    if match is None:
        assert check_patch_config(size, tokens, scales) == [tuple(s) for s in scales]
    else:
        with pytest.raises(InputError, match=match) as err:
            check_patch_config(size, tokens, scales)
        assert "model.matching.patch_scales" in str(err.value)


def test_patch_pixel_indices_layout():
    # 4 x 6 image, 2 x 3 patches of 2 x 2 pixels
    idx = patch_pixel_indices(4, 6, (2, 3), stride=1)
    assert (
        idx.tolist()[0] == [0, 1, 6, 7]
        and idx.tolist()[1] == [2, 3, 8, 9]
        and idx.tolist()[3] == [12, 13, 18, 19]
    )
    idx = patch_pixel_indices(4, 6, (2, 3), stride=2)
    assert idx[:, 0].tolist() == [0, 2, 4, 12, 14, 16] and idx.shape == (6, 1)
    uv = flat_to_pixels(torch.tensor([0, 7, 23]), 6)
    assert uv.tolist() == [[0, 0], [1, 1], [5, 3]]
    for scale in [(6, 8), (3, 4)]:  # stride 1: the blocks partition the image
        idx = patch_pixel_indices(48, 64, scale, stride=1)
        assert torch.equal(torch.sort(idx.flatten()).values, torch.arange(48 * 64))


def _hand_case(point1_shift):
    """A 2 x 4 image: level 0 = two 2 x 2 patches A (u < 2), B (u >= 2); level 1 = the whole
    image."""
    grid = ImagePatchGrid.build(2, 4, [(1, 2), (1, 1)], stride=1)
    k = torch.tensor([[100.0, 0, 0], [0, 100.0, 0], [0, 0, 1]])
    depth = torch.tensor(
        [[1.0, 2.0, 5.0, 5.0], [1.0, 0.0, 5.0, 5.0]]
    )  # A: (1,0) far, (1,1) no depth
    p0 = backproject(torch.tensor([[0.0, 0.0]]), torch.tensor([1.0]), k)[0]
    p1 = backproject(torch.tensor([[0.0, 1.0]]), torch.tensor([1.0]), k)[0] + torch.tensor(
        [point1_shift, 0, 0]
    )
    points = torch.stack([p0, p1, torch.tensor([0.0, 0.0, 3.0]), p0 + 0.001])
    knn = torch.tensor([[0, 1, 2], [3, 4, 4]])  # node X = points 0-2; node Y = point 3 (masked out)
    knn_masks = knn < 4
    return dict(
        grid=grid,
        depth=depth,
        intrinsics=k,
        img_patch_masks=torch.ones(3, dtype=torch.bool),
        pcd_points=points,
        pcd_pixels=project(points, k)[0],
        patch_indices=knn,
        patch_point_masks=knn_masks,
        pcd_patch_masks=torch.tensor([True, False]),
    )


def _as_dict(ov):
    return {
        (int(i), int(p)): (float(a), float(b))
        for i, p, a, b in zip(
            ov.img_indices, ov.pcd_indices, ov.img_overlaps, ov.pcd_overlaps, strict=False
        )
    }


def test_patch_overlaps_hand_built():
    # A: valid pixels (0,0),(1,0),(0,1); (0,0),(0,1) match -> 2/3; node X: p0, p1 match, p2 not ->
    # 2/3. Level 1 (global patch 2): the same 2 matching pixels out of 7 valid ones. B is 5 m away.
    got = _as_dict(patch_overlaps(**_hand_case(0.006), radius_3d=0.0375, radius_2d=8.0))
    assert got.keys() == {(0, 0), (2, 0)}
    assert got[(0, 0)] == pytest.approx((2 / 3, 2 / 3)) and got[(2, 0)] == pytest.approx(
        (2 / 7, 2 / 3)
    )
    # p1 is 0.6 px from pixel (0,1): a 0.5 px 2D radius drops that match on both sides
    got = _as_dict(patch_overlaps(**_hand_case(0.006), radius_3d=0.0375, radius_2d=0.5))
    assert got[(0, 0)] == pytest.approx((1 / 3, 1 / 3)) and got[(2, 0)] == pytest.approx(
        (1 / 7, 1 / 3)
    )
    # a 3D radius below 6 mm drops it too
    ov = patch_overlaps(**_hand_case(0.006), radius_3d=0.005, radius_2d=8.0)
    assert _as_dict(ov)[(0, 0)] == pytest.approx((1 / 3, 1 / 3))
    dense = ov.dense(3, 2, "max")
    assert (
        dense.shape == (3, 2)
        and dense[0, 0] == pytest.approx(1 / 3)
        and dense.sum() == ov.max_overlaps.sum()
    )
    # an image patch masked out never pairs
    case = _hand_case(0.006)
    case["img_patch_masks"] = torch.tensor([False, True, True])
    assert _as_dict(patch_overlaps(**case, radius_3d=0.0375, radius_2d=8.0)).keys() == {(2, 0)}


def _brute(
    grid,
    depth,
    intrinsics,
    img_patch_masks,
    pcd_points,
    pcd_pixels,
    patch_indices,
    patch_point_masks,
    pcd_patch_masks,
    r3,
    r2,
):
    out = {}
    w = grid.width
    for level, idx in enumerate(grid.pixel_indices):
        for i, p in itertools.product(range(idx.shape[0]), range(patch_indices.shape[0])):
            g = grid.offsets[level] + i
            if not (img_patch_masks[g] and pcd_patch_masks[p]):
                continue
            px = [(int(f) % w, int(f) // w) for f in idx[i] if depth.reshape(-1)[f] > 0]
            pts = [
                int(b) for b, ok in zip(patch_indices[p], patch_point_masks[p], strict=False) if ok
            ]
            if not px or not pts:
                continue
            uv = torch.tensor(px, dtype=depth.dtype)
            ip = backproject(uv, torch.stack([depth[v, u] for u, v in px]), intrinsics)
            ipx = uv
            pp, ppx = pcd_points[pts], pcd_pixels[pts]

            def hits(src, src_px, dst, dst_px):
                n = 0
                for a in range(len(src)):
                    d = (dst - src[a]).norm(dim=1)
                    j = int(d.argmin())
                    n += bool(d[j] < r3) and bool((src_px[a] - dst_px[j]).norm() < r2)
                return n / len(src)

            oi, op = hits(ip, ipx, pp, ppx), hits(pp, ppx, ip, ipx)
            if oi > 0 and op > 0:
                out[(g, p)] = (oi, op)
    return out


@pytest.mark.parametrize("seed,r3,r2", [(3, 0.05, 4.0), (4, 0.05, 0.8), (5, 0.03, 1.5)])
def test_patch_overlaps_match_brute_force(seed, r3, r2):
    """Level 0 (2 x 2 blocks) and level 1 (3 x 4 blocks) take different strided pixels."""
    g = torch.Generator().manual_seed(seed)
    h, w = 6, 8
    grid = ImagePatchGrid.build(h, w, [(3, 4), (2, 2)], stride=2)
    k = torch.tensor([[50.0, 0, 4], [0, 50.0, 3], [0, 0, 1]], dtype=torch.float64)
    depth = 1 + 0.2 * torch.rand(h, w, generator=g, dtype=torch.float64)
    depth[torch.rand(h, w, generator=g) < 0.15] = 0
    uv = torch.rand(40, 2, generator=g, dtype=torch.float64) * torch.tensor([w - 1.0, h - 1.0])
    points = backproject(uv, 1 + 0.2 * torch.rand(40, generator=g, dtype=torch.float64), k)
    points = points + 0.01 * torch.randn(40, 3, generator=g, dtype=torch.float64)
    nodes = points[torch.randperm(40, generator=g)[:5]]
    owner = torch.cdist(points, nodes).argmin(1)
    size = int(torch.bincount(owner, minlength=5).max())
    knn = torch.full((5, size), 40)
    for node in range(5):
        mine = torch.nonzero(owner == node)[:, 0]
        knn[node, : len(mine)] = mine
    args = dict(
        grid=grid,
        depth=depth,
        intrinsics=k,
        img_patch_masks=torch.rand(grid.num_patches, generator=g) > 0.1,
        pcd_points=points,
        pcd_pixels=project(points, k)[0],
        patch_indices=knn,
        patch_point_masks=knn < 40,
        pcd_patch_masks=torch.tensor([True, True, False, True, True]),
    )
    want = _brute(**args, r3=r3, r2=r2)
    assert len(want) >= 3 and {key[0] >= 12 for key in want} == {
        False,
        True,
    }  # pairs on both levels
    got = _as_dict(patch_overlaps(**args, radius_3d=r3, radius_2d=r2))
    assert got.keys() == want.keys()
    for key in want:
        assert got[key] == pytest.approx(want[key])
