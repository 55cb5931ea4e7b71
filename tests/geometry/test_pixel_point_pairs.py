"""The GT pixel-point pair rule: known cases, each site's former formula bit for bit, gradcheck of
the distances."""

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from mincd_bench.config import load_config
from mincd_bench.data.pairs import gt_correspondences, nearest_neighbor
from mincd_bench.geometry.camera import apply_transform, backproject, depth_to_points, project
from mincd_bench.geometry.pixel_point_pairs import is_gt_pair, pixel_point_distances
from tests.models.test_matr import synthetic_pair


@pytest.fixture()
def sample():
    """A box-room pair (in float64: the conftest's default dtype)."""
    return synthetic_pair(load_config("smoke"))


def _mixed(sample, seed=0):
    """40 GT pixels and 20 random ones; 50 GT points, 10 random ones and 5 behind the camera; a
    depth map with holes; a pose 1 cm off the GT."""
    g = torch.Generator().manual_seed(seed)
    h, w = sample.depth.shape
    random_pixels = torch.stack(
        [torch.randint(0, w, (20,), generator=g), torch.randint(0, h, (20,), generator=g)], 1
    )
    pixels = torch.cat([sample.corr_pixels[:40], random_pixels]).double()
    behind = apply_transform(
        torch.tensor([[0.1, 0.0, -1.0]]).expand(5, 3) * torch.arange(1.0, 6.0)[:, None],
        torch.linalg.inv(sample.cloud_to_camera),
    )
    points = torch.cat(
        [
            sample.points[sample.corr_indices[:50]],
            sample.points[torch.randint(0, 400, (10,), generator=g)],
            behind,
        ]
    )
    depth = sample.depth.clone()
    depth[::3] = 0
    pose = sample.cloud_to_camera.clone()
    pose[:3, 3] += 0.01
    return pixels, points, depth, sample.intrinsics, pose


def test_gt_pairs_on_known_pose(sample):
    pix, idx = sample.corr_pixels[:30].double(), sample.corr_indices[:30]
    pairs = pixel_point_distances(
        pix, sample.depth, sample.points[idx], sample.cloud_to_camera, sample.intrinsics
    )
    c = pairs.gt_pairs(0.0375, 2.0)
    assert c.shape == (30, 30) and c.diagonal().all()  # every GT pair is found
    # a wrong pose or a pixel without depth gives no pair
    shifted = sample.cloud_to_camera.clone()
    shifted[:3, 3] += 0.5
    assert (
        not pixel_point_distances(pix, sample.depth, sample.points[idx], shifted, sample.intrinsics)
        .gt_pairs(0.0375, 2.0)
        .any()
    )
    no_depth = torch.zeros_like(sample.depth)
    assert (
        not pixel_point_distances(
            pix, no_depth, sample.points[idx], sample.cloud_to_camera, sample.intrinsics
        )
        .gt_pairs(0.0375, 2.0)
        .any()
    )


@pytest.mark.parametrize("lib", [np, torch])
def test_rule_is_strict_and_needs_both_depths(lib):
    d3 = lib.asarray([0.01, 0.0375, 0.01, 0.01, 0.01])
    d2 = lib.asarray([1.0, 1.0, 8.0, 1.0, 1.0])
    pixel_z = lib.asarray([2.0, 2.0, 2.0, 0.0, 2.0])
    point_z = lib.asarray([2.0, 2.0, 2.0, 2.0, -0.5])
    assert is_gt_pair(d3, d2, 0.0375, 8.0).tolist() == [True, False, False, True, True]
    assert is_gt_pair(d3, d2, 0.0375, 8.0, pixel_z, point_z).tolist() == [
        True,
        False,
        False,
        False,
        False,
    ]


def _old_bpnp_matrix(pixels, points, depth, intrinsics, cloud_to_camera, radius_3d, radius_2d):
    """methods/bpnp.py's ``gt_correspondence_matrix`` before the rule moved here."""
    dtype = points.dtype
    u, v = pixels[:, 0].long(), pixels[:, 1].long()
    z = depth[v, u].to(dtype)
    k = intrinsics.to(dtype)
    img_pts = backproject(pixels.to(dtype), z, k)
    cam = apply_transform(points, cloud_to_camera.to(dtype))
    proj, _ = project(cam, k)
    d3 = torch.cdist(img_pts, cam, compute_mode="donot_use_mm_for_euclid_dist")
    d2 = torch.cdist(pixels.to(dtype), proj, compute_mode="donot_use_mm_for_euclid_dist")
    return (d3 < radius_3d) & (d2 < radius_2d) & (z > 0)[:, None] & (cam[:, 2] > 0)[None, :]


def _old_circle_masks(
    corr_pixels, points, depth, intrinsics, cloud_to_camera, pos3, pos2, neg3, neg2
):
    """losses/circle.py's FineCircleLoss masks before the rule moved here:
    ``(d3, d2, pos, neg)``."""
    u, v = corr_pixels[:, 0].long(), corr_pixels[:, 1].long()
    dtype = points.dtype
    pix = corr_pixels.to(dtype)
    img_pts = backproject(pix, depth[v, u].to(dtype), intrinsics.to(dtype))
    pcd_pts = apply_transform(points, cloud_to_camera.to(dtype))
    pcd_pix, _ = project(pcd_pts, intrinsics.to(dtype))
    d3 = torch.cdist(img_pts, pcd_pts, compute_mode="donot_use_mm_for_euclid_dist")
    d2 = torch.cdist(pix, pcd_pix, compute_mode="donot_use_mm_for_euclid_dist")
    return d3, d2, (d3 < pos3) & (d2 < pos2), (d3 > neg3) | (d2 > neg2)


def _old_gt_correspondences(depth, intrinsics, points, cloud_to_camera, radius_3d, radius_2d):
    """data/pairs.py's ``gt_correspondences`` before the rule moved here."""
    from scipy.spatial import cKDTree

    img_points, img_pixels = depth_to_points(depth, intrinsics)
    if len(img_points) == 0 or len(points) == 0:
        return np.zeros((0, 2), np.int64), np.zeros((0,), np.int64)
    cam_points = apply_transform(points.astype(np.float64), cloud_to_camera.astype(np.float64))
    d_pi, pix_of_point = nearest_neighbor(img_points, cam_points, 1)
    _, point_of_pix = cKDTree(cam_points).query(img_points[pix_of_point], k=1, workers=1)
    keep = (point_of_pix == np.arange(len(points))) & (d_pi < radius_3d)
    proj, z = project(cam_points[keep], intrinsics.astype(np.float64))
    d2 = np.linalg.norm(proj - img_pixels[pix_of_point[keep]], axis=1)
    sel = np.flatnonzero(keep)[(d2 < radius_2d) & (z > 0)]
    return img_pixels[pix_of_point[sel]].astype(np.int64), sel.astype(np.int64)


@pytest.mark.parametrize("radii", [(0.0375, 2.0), (0.1, 8.0), (0.5, 30.0)])
def test_bpnp_matrix_equals_the_former_formula(sample, radii):
    pixels, points, depth, k, pose = _mixed(sample)
    old = _old_bpnp_matrix(pixels, points, depth, k, pose, *radii)
    new = pixel_point_distances(pixels, depth, points, pose, k).gt_pairs(*radii)
    assert torch.equal(old, new) and old.any() and not old.all()


def test_fine_circle_masks_equal_the_former_formula(sample):
    pixels, points, depth, k, pose = _mixed(sample)
    pixels = pixels.long()
    d3, d2, pos, neg = _old_circle_masks(pixels, points, depth, k, pose, 0.0375, 8.0, 0.1, 12.0)
    dist = pixel_point_distances(pixels, depth, points, pose, k)
    assert torch.equal(dist.dist_3d, d3) and torch.equal(dist.dist_2d, d2)
    assert torch.equal(is_gt_pair(dist.dist_3d, dist.dist_2d, 0.0375, 8.0), pos) and pos.any()
    assert torch.equal((dist.dist_3d > 0.1) | (dist.dist_2d > 12.0), neg)


@pytest.mark.parametrize("radii", [(0.0375, 8.0), (0.02, 1.0), (0.2, 50.0)])
def test_dataset_gt_pairs_equal_the_former_selection(sample, radii):
    _, points, depth, k, pose = _mixed(sample)
    points = torch.cat([points, sample.points]).float().numpy()
    args = (depth.numpy(), k.numpy(), points, pose.numpy(), *radii)
    old, new = _old_gt_correspondences(*args), gt_correspondences(*args)
    assert len(old[1]) > 0
    for a, b in zip(old, new, strict=False):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def test_gradcheck_distances():
    k = torch.tensor([[50.0, 0, 16], [0, 50.0, 12], [0, 0, 1]])
    depth = 1.0 + torch.rand(24, 32, generator=torch.Generator().manual_seed(3))
    pixels = torch.tensor([[4.0, 4.0], [20.0, 10.0], [28.0, 20.0]])
    points = (
        torch.rand(4, 3, generator=torch.Generator().manual_seed(4)) - 0.5
    ) * 0.4 + torch.tensor([0.0, 0.0, 1.5])
    pose = torch.eye(4)
    pose[:3, 3] = torch.tensor([0.02, -0.01, 0.05])

    def distances(p, t, kk):
        d = pixel_point_distances(pixels, depth, p, t, kk)
        return d.dist_3d, d.dist_2d, d.point_depth

    assert gradcheck(
        distances, (points.requires_grad_(), pose.requires_grad_(), k.requires_grad_())
    )
