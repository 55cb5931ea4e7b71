import numpy as np
import pytest

from mincd_bench.data.pairs import (
    axis_angle_matrix,
    gt_correspondences,
    nearest_neighbor,
    random_small_transform,
)
from mincd_bench.geometry.camera import (
    apply_transform,
    depth_to_points,
    inverse_transform,
    make_transform,
)

K = np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])


def plane_depth(z=2.0, h=48, w=64):
    return np.full((h, w), z, dtype=np.float32)


def test_gt_correspondences_recovers_known_pixels():
    depth = plane_depth()
    cam_points, pixels = depth_to_points(depth, K)
    gt = make_transform(axis_angle_matrix(np.array([0, 1.0, 0]), 0.2), np.array([0.1, 0.0, 0.3]))
    cloud = apply_transform(
        cam_points[::7], inverse_transform(gt)
    )  # every 7th pixel's point, in the cloud frame
    corr_pixels, corr_idx = gt_correspondences(depth, K, cloud, gt, 0.0375, 8.0)
    assert len(corr_idx) == len(cloud)  # each point is exactly on its pixel's ray: all mutual
    assert np.array_equal(corr_pixels, pixels[::7][corr_idx])


def test_gt_correspondences_radii_and_mutuality():
    depth = plane_depth()
    cam_points, _ = depth_to_points(depth, K)
    far = cam_points[:5] + np.array([0, 0, 0.05])  # 5 cm behind the plane: beyond 3.75 cm
    near = cam_points[100:105] + np.array([0, 0, 0.02])  # 2 cm: kept
    dup = cam_points[200:201] + np.array(
        [0, 0, 0.001]
    )  # two points near one pixel: only the closer one kept
    cloud = np.concatenate([far, near, dup, cam_points[200:201] + np.array([0, 0, 0.01])])
    _, idx = gt_correspondences(depth, K, cloud, np.eye(4), 0.0375, 8.0)
    assert set(idx.tolist()) == {5, 6, 7, 8, 9, 10}
    _, idx2 = gt_correspondences(depth, K, cloud, np.eye(4), 0.0375, 0.0)  # 2D radius 0 drops all
    assert len(idx2) == 0
    empty_pix, empty_idx = gt_correspondences(
        np.zeros_like(depth), K, cloud, np.eye(4), 0.0375, 8.0
    )
    assert empty_pix.shape == (0, 2) and empty_idx.shape == (0,)


def test_augmentation_keeps_gt_consistent():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(100, 3))
    center = points.mean(0)
    moved = random_small_transform(rng, center, 0.1 * np.pi / np.sqrt(3), 0.0)
    # rotation about the centroid: the centroid stays put when translation noise is 0
    assert np.allclose(apply_transform(center[None], moved)[0], center)
    angle = np.degrees(np.arccos((np.trace(moved[:3, :3]) - 1) / 2))
    assert angle <= np.degrees(0.1 * np.pi / np.sqrt(3)) + 1e-9
    gt = make_transform(axis_angle_matrix(np.array([1.0, 0, 0]), 0.3), np.array([0, 0.2, 1.0]))
    new_gt = gt @ np.linalg.inv(moved)
    assert np.allclose(
        apply_transform(apply_transform(points, moved), new_gt), apply_transform(points, gt)
    )


@pytest.mark.parametrize("angle", [0.0, 0.5, np.pi])
def test_axis_angle_is_rotation(angle):
    r = axis_angle_matrix(np.array([0.0, 0.6, 0.8]), angle)
    assert np.allclose(r.T @ r, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)


def test_nearest_rigid_projects_to_rotation():
    from mincd_bench.data.io import nearest_rigid

    t = make_transform(
        axis_angle_matrix(np.array([0, 0, 1.0]), 0.4) * (1 - 3e-4), np.array([1.0, 2, 3])
    )
    r = nearest_rigid(t)
    assert np.allclose(r[:3, :3].T @ r[:3, :3], np.eye(3), atol=1e-12) and np.allclose(
        r[:3, 3], [1, 2, 3]
    )
    assert np.allclose(r[:3, :3], axis_angle_matrix(np.array([0, 0, 1.0]), 0.4), atol=1e-9)


def _all_pixel_gt(depth, intrinsics, points, cloud_to_camera, radius_3d, radius_2d):
    """The GT search as first written: every valid pixel searched for its nearest point."""
    from scipy.spatial import cKDTree

    from mincd_bench.geometry.camera import project

    img_points, img_pixels = depth_to_points(depth, intrinsics)
    cam_points = apply_transform(points.astype(np.float64), cloud_to_camera.astype(np.float64))
    d_pi, pix_of_point = cKDTree(img_points).query(cam_points, k=1)
    _, point_of_pix = cKDTree(cam_points).query(img_points, k=1)
    keep = (point_of_pix[pix_of_point] == np.arange(len(points))) & (d_pi < radius_3d)
    proj, z = project(cam_points[keep], intrinsics.astype(np.float64))
    d2 = np.linalg.norm(proj - img_pixels[pix_of_point[keep]], axis=1)
    sel = np.flatnonzero(keep)[(d2 < radius_2d) & (z > 0)]
    return img_pixels[pix_of_point[sel]], sel


@pytest.mark.parametrize("case", ["random", "ties"])
def test_gt_correspondences_equal_the_all_pixel_search(case):
    rng = np.random.default_rng(5)
    depth = plane_depth() + rng.uniform(0, 0.3, (48, 64)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0  # holes
    cam_points, _ = depth_to_points(depth, K)
    if case == "ties":  # each point duplicated, and points on pixels' rays: equal distances
        depth = plane_depth()
        cam_points, _ = depth_to_points(depth, K)
        mid = 0.5 * (
            cam_points[:-1] + cam_points[1:]
        )  # halfway between neighbouring pixels' points
        cloud = np.concatenate(
            [cam_points[::3], cam_points[::3], cam_points[1::5] + [0, 0, 0.01], mid[::4]]
        )
    else:
        cloud = cam_points[rng.choice(len(cam_points), 900, replace=False)] + rng.normal(
            0, 0.01, (900, 3)
        )
    gt = make_transform(axis_angle_matrix(np.array([0, 1.0, 0]), 0.1), np.array([0.02, 0.0, 0.05]))
    cloud = apply_transform(cloud, inverse_transform(gt)).astype(np.float32)
    pixels, idx = gt_correspondences(depth, K, cloud, gt, 0.0375, 8.0)
    ref_pixels, ref_idx = _all_pixel_gt(depth, K, cloud, gt, 0.0375, 8.0)
    assert len(idx) > 100
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_array_equal(pixels, ref_pixels)


def _fields(sample):
    return {k: v for k, v in vars(sample).items() if k != "extras"}


def test_frame_cache_gives_the_samples_of_fresh_reads(tiny_prepared):
    import pickle

    import torch

    from mincd_bench.config import load_config
    from mincd_bench.data.pairs import PairDataset
    from mincd_bench.data.prepared import load_pairs

    cfg = load_config("smoke", ["data.image_size=[24, 32]"])  # resized from 48x64
    pairs = load_pairs(tiny_prepared, "train", None)
    cached = PairDataset(pairs, cfg.data, train=True)
    fresh = PairDataset(pairs, cfg.data, train=True)
    fresh.frame_cache_bytes = 0
    for epoch in range(2):
        for i in range(len(pairs)):
            a = cached.sample(i, np.random.default_rng([epoch, i]))
            b = fresh.sample(i, np.random.default_rng([epoch, i]))
            assert a.image.shape[-2:] == (24, 32)
            for key, value in _fields(a).items():
                other = _fields(b)[key]
                assert (
                    torch.equal(value, other) if isinstance(value, torch.Tensor) else value == other
                ), key
            a.image_u8.zero_()  # a caller writing into its sample leaves the cache as it was
            a.depth.zero_()
    assert len(cached._frames) == len(pairs) and not fresh._frames
    assert pickle.loads(pickle.dumps(cached))._frames == {}  # workers start with an empty cache
    small = PairDataset(pairs, cfg.data)
    small.frame_cache_bytes = 2 * sum(x.nbytes for x in cached.frames(0))
    for i in range(len(pairs)):
        small.frames(i)
    assert len(small._frames) == 2 and small._frame_bytes <= small.frame_cache_bytes


def test_nearest_neighbor_equals_the_balanced_tree_query():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(7)
    grid = (
        np.stack(np.meshgrid(np.arange(30), np.arange(20), [0.0], indexing="ij"), -1).reshape(-1, 3)
        * 0.01
    )
    cases = {
        "random": (rng.random((5000, 3)), rng.random((3000, 3))),
        "lattice midpoints": (
            grid,
            0.5 * (grid[:-1] + grid[1:]),
        ),  # two nearest at the same distance
        "duplicates": (np.concatenate([grid, grid]), grid + 0.001),
        "one point": (grid[:1], grid[:5]),
    }
    for name, (data, queries) in cases.items():
        dist, idx = nearest_neighbor(data, queries, workers=2)
        ref_d, ref_i = cKDTree(data).query(queries, k=1)
        np.testing.assert_array_equal(idx, ref_i, err_msg=name)
        np.testing.assert_array_equal(dist, ref_d, err_msg=name)
        assert idx.dtype == ref_i.dtype and dist.dtype == ref_d.dtype
        if name != "random" and name != "one point":  # the cases do tie
            two = cKDTree(data).query(queries, k=2)[0]
            assert (two[:, 0] == two[:, 1]).sum() > 10, name


def test_max_depth_is_a_config_key_the_pair_builder_reads(tiny_prepared):
    from mincd_bench.config import load_config
    from mincd_bench.data.pairs import PairDataset
    from mincd_bench.data.prepared import load_pairs

    pairs = load_pairs(tiny_prepared, "train", None)
    full = PairDataset(pairs, load_config("smoke").data).frames(0)[
        1
    ]  # 48x64 as prepared: no resizing
    limit = float(np.median(full[full > 0]))
    near = PairDataset(pairs, load_config("smoke", [f"data.max_depth={limit}"]).data)
    assert near.cfg.max_depth == limit
    depth = near.frames(0)[1]
    assert 0 < int((full > limit).sum()) < int((full > 0).sum())
    np.testing.assert_array_equal(depth, np.where(full > limit, 0.0, full))
    np.testing.assert_array_equal(near.sample(0, np.random.default_rng(0)).depth.numpy(), depth)
