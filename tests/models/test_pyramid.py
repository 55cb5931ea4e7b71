import json
import pickle

import numpy as np
import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.data.batch import PairSample
from mincd_bench.errors import InputError
from mincd_bench.models.pyramid import (
    PointPyramid,
    PyramidTransform,
    build_pyramid,
    calibrate_neighbor_limits,
    grid_subsample,
    histogram_size,
)


def _cloud(n=600, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((n, 3)) * np.array([0.6, 0.5, 0.4])).astype(np.float32)


def _check_neighbors(ours, q, s, radius, limit):
    """Against all-pairs distances: same neighbour sets within ``radius`` (strict) up to ``limit``
    (the ``limit`` nearest when capped; ties, e.g. a 2-point voxel's centroid, may swap), nearest
    first, padded with ``len(s)``. Returns the number of capped rows."""
    ours = ours.numpy()
    assert ours.dtype == np.int64 and ours.shape == (len(q), limit)
    d = np.linalg.norm(q[:, None].astype(np.float64) - s[None].astype(np.float64), axis=-1)
    capped = 0
    for i in range(len(q)):
        inside = np.flatnonzero(d[i] < radius)
        valid = ours[i][ours[i] < len(s)]
        assert (ours[i][len(valid) :] == len(s)).all()  # padding only at the end
        assert len(valid) == min(limit, len(inside))
        assert np.all(np.diff(d[i, valid]) >= -1e-12)  # nearest first
        if len(inside) <= limit:
            assert set(valid) == set(inside)
        else:
            capped += 1
            np.testing.assert_allclose(d[i, valid], np.sort(d[i, inside])[:limit], atol=1e-12)
    return capped


def test_grid_subsample_is_voxel_centroids():
    pts = _cloud(500)
    voxel = 0.1
    cells = {}
    for p in pts.astype(np.float64):
        cells.setdefault(tuple(np.floor(p / voxel).astype(int)), []).append(p)
    expected = np.array(sorted((np.mean(v, 0) for v in cells.values()), key=tuple))
    ours = grid_subsample(pts, voxel)
    assert ours.dtype == np.float32 and ours.shape == expected.shape
    np.testing.assert_allclose(np.array(sorted(ours.tolist())), expected, atol=1e-6)
    # every centroid lies inside its own voxel
    assert len({tuple(np.floor(c / voxel).astype(int)) for c in ours.astype(np.float64)}) == len(
        ours
    )


def test_pyramid_matches_brute_force():
    pts = _cloud(700)
    voxel, radius, limits = 0.025, 0.0625, [12, 9, 7]
    pyr = build_pyramid(torch.from_numpy(pts), 3, voxel, radius, limits)
    assert pyr.num_levels == 3 and len(pyr.subsampling) == 2 and len(pyr.upsampling) == 2
    np.testing.assert_array_equal(pyr.points[0].numpy(), pts)  # level 0 = the input, unsubsampled
    for level in range(1, 3):
        np.testing.assert_allclose(
            pyr.points[level].numpy(),
            grid_subsample(pyr.points[level - 1].numpy(), voxel * 2**level),
        )
        assert len(pyr.points[level]) < len(pyr.points[level - 1])
    capped = padded = 0
    for level in range(3):
        p = pyr.points[level].numpy()
        r = radius * 2**level
        capped += _check_neighbors(pyr.neighbors[level], p, p, r, limits[level])
        padded += int((pyr.neighbors[level] == len(p)).any(1).sum())
        if level < 2:
            nxt = pyr.points[level + 1].numpy()
            _check_neighbors(pyr.subsampling[level], nxt, p, r, limits[level])
            _check_neighbors(pyr.upsampling[level], p, nxt, 2 * r, limits[level + 1])
            assert (
                pyr.upsampling[level][:, 0] < len(nxt)
            ).all()  # every point has a coarser neighbour
    assert capped > 0 and padded > 0  # the limits cut some neighbourhoods, others are padded
    assert pyr.radii == pytest.approx((0.0625, 0.125, 0.25))


def test_pyramid_to_and_bad_input():
    pyr = build_pyramid(_cloud(100), 2, 0.05, 0.125, [8, 8])
    moved = pyr.to("cpu")
    assert isinstance(moved, PointPyramid) and moved.points[1].shape == pyr.points[1].shape
    with pytest.raises(InputError, match="neighbor_limits"):
        build_pyramid(_cloud(100), 2, 0.05, 0.125, [8])
    with pytest.raises(InputError, match="points"):
        build_pyramid(np.zeros((5, 2)), 2, 0.05, 0.125, [8, 8])
    with pytest.raises(InputError, match="finite"):
        build_pyramid(np.full((5, 3), np.nan), 2, 0.05, 0.125, [8, 8])


def test_calibration_percentile_against_brute_force():
    clouds = [_cloud(300, seed=s) for s in range(3)]
    voxel, radius = 0.025, 0.0625
    limits = calibrate_neighbor_limits(
        clouds, 2, voxel, radius, percentile=0.8, sample_threshold=None
    )
    hist_n = histogram_size(voxel, radius)
    for level in range(2):
        counts = []
        for c in clouds:
            p = c if level == 0 else grid_subsample(c, voxel * 2)
            d = np.linalg.norm(p[:, None].astype(np.float64) - p[None], axis=-1)
            counts.append((d < radius * 2**level).sum(1))
        counts = np.sort(np.concatenate(counts))
        counts = counts[counts < hist_n]
        # the smallest count c such that at least 80 % of the points have <= c neighbours
        expected = counts[int(np.ceil(0.8 * len(counts))) - 1]
        assert limits[level] == expected


def test_calibration_stops_after_sample_threshold():
    clouds = [_cloud(300, seed=s) for s in range(4)]
    first = calibrate_neighbor_limits(clouds[:1], 2, 0.025, 0.0625, sample_threshold=None)

    def gen():
        yield clouds[0]
        raise AssertionError("read past the threshold")

    assert calibrate_neighbor_limits(gen(), 2, 0.025, 0.0625, sample_threshold=10) == first


def test_calibration_cache(tmp_path):
    cache = tmp_path / "limits.json"
    clouds = [_cloud(300, seed=s) for s in range(2)]
    limits = calibrate_neighbor_limits(
        clouds, 3, 0.025, 0.0625, cache=cache, fingerprint="toy-train"
    )
    assert cache.is_file()

    def untouched():
        raise AssertionError("the cache hit must not read the clouds")
        yield

    assert (
        calibrate_neighbor_limits(
            untouched(), 3, 0.025, 0.0625, cache=cache, fingerprint="toy-train"
        )
        == limits
    )
    # other params or another dataset: a new entry in the same file
    calibrate_neighbor_limits(
        clouds, 3, 0.025, 0.0625, percentile=0.5, cache=cache, fingerprint="toy-train"
    )
    assert len(json.loads(cache.read_text())) == 2
    calibrate_neighbor_limits(clouds[:1], 3, 0.025, 0.0625, cache=cache, fingerprint="toy-other")
    assert len(json.loads(cache.read_text())) == 3
    # no fingerprint: the clouds are hashed, so changed clouds miss the cache
    a = calibrate_neighbor_limits(clouds, 3, 0.025, 0.0625, cache=cache)
    assert a == limits and len(json.loads(cache.read_text())) == 4
    cache.write_text("not json")
    with pytest.raises(InputError, match="limits.json"):
        calibrate_neighbor_limits(clouds, 3, 0.025, 0.0625, cache=cache, fingerprint="toy-train")


def _sample(points):
    n = len(points)
    return PairSample(
        image=torch.zeros(1, 4, 4),
        image_u8=torch.zeros(4, 4, dtype=torch.uint8),
        depth=torch.zeros(4, 4),
        points=torch.from_numpy(points),
        feats=torch.ones(n, 1),
        intrinsics=torch.eye(3),
        cloud_to_camera=torch.eye(4),
        corr_pixels=torch.zeros(0, 2, dtype=torch.long),
        corr_indices=torch.zeros(0, dtype=torch.long),
        scene="s",
        dataset="d",
        pair_id="p",
        overlap=1.0,
    )


def test_pyramid_transform_pickles_and_sets_extras():
    cfg = load_config("smoke").model.point
    transform = PyramidTransform.from_config(cfg, [10, 10, 10, 10][: cfg.num_stages])
    assert transform.radius == pytest.approx(cfg.voxel_size * cfg.kpconv_radius)
    clone = pickle.loads(pickle.dumps(transform))
    sample = clone(_sample(_cloud(200)))
    pyr = sample.extras["pyramid"]
    assert isinstance(pyr, PointPyramid) and pyr.num_levels == cfg.num_stages
    ref = transform(_sample(_cloud(200)))
    for a, b in zip(pyr.neighbors, ref.extras["pyramid"].neighbors, strict=False):
        assert torch.equal(a, b)


def _one_thread_pyramid(points, num_stages, voxel, radius, limits):
    """The pyramid as it was first built (one tree per level, one-thread ``cKDTree.query``):
    the indices the committed trunk was trained on."""
    from scipy.spatial import cKDTree

    from mincd_bench.models.pyramid import level_points

    levels = level_points(points, num_stages, voxel)
    trees = [cKDTree(p) for p in levels]
    out = {}
    for level in range(num_stages):
        r = radius * 2**level
        out[f"neighbors{level}"] = trees[level].query(
            levels[level], k=limits[level], distance_upper_bound=r
        )[1]
        if level + 1 < num_stages:
            out[f"subsampling{level}"] = trees[level].query(
                levels[level + 1], k=limits[level], distance_upper_bound=r
            )[1]
            out[f"upsampling{level}"] = trees[level + 1].query(
                levels[level], k=limits[level + 1], distance_upper_bound=2 * r
            )[1]
    return levels, out


def _tied_clouds():
    """Clouds whose searches tie: a lattice at the voxel pitch (equidistant neighbours), the same
    lattice with every point twice (zero distances), and a random cloud with 20 % duplicates."""
    voxel = 0.025
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in (14, 11, 6)], indexing="ij"), -1).reshape(
        -1, 3
    )
    lattice = (grid * voxel + 0.0101).astype(np.float32)
    rng = np.random.default_rng(3)
    rand = _cloud(3000, seed=4)
    rand = np.concatenate([rand, rand[rng.choice(len(rand), 600, replace=False)]])
    return [lattice, np.repeat(lattice, 2, axis=0), rng.permutation(rand)]


@pytest.mark.parametrize("cloud", range(3))
def test_threaded_search_gives_the_one_thread_indices(cloud):
    pts = _tied_clouds()[cloud]
    voxel, radius, limits = 0.025, 0.0625, [20, 14, 11, 6]
    levels, ref = _one_thread_pyramid(pts, 4, voxel, radius, limits)
    ties = padded = 0
    for workers in (None, 1, 2, 3):
        pyr = build_pyramid(pts, 4, voxel, radius, limits, workers=workers)
        for level in range(4):
            np.testing.assert_array_equal(pyr.points[level].numpy(), levels[level])
            for kind in ("neighbors", "subsampling", "upsampling"):
                if kind != "neighbors" and level == 3:
                    continue
                ours = getattr(pyr, kind)[level]
                assert ours.dtype == torch.int64
                np.testing.assert_array_equal(
                    ours.numpy(), ref[f"{kind}{level}"], err_msg=f"{kind}[{level}]"
                )
    for level in range(4):  # the clouds do exercise ties and padding
        idx = ref[f"neighbors{level}"]
        p = levels[level].astype(np.float64)
        valid = idx < len(p)
        padded += int((~valid).any(1).sum())
        d = np.linalg.norm(p[np.minimum(idx, len(p) - 1)] - p[:, None], axis=-1)
        ties += int(((np.diff(d, axis=1) == 0) & valid[:, 1:]).sum())
    assert ties > 0 and padded > 0
