"""+BPnPNet's keypoints from MATR's output: distinct, best first, capped."""

from __future__ import annotations

import copy

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.models.bpnp_keypoints import select_keypoints
from mincd_bench.models.matr import MatrOutput
from tests.models.test_matr import synthetic_pair


@pytest.fixture(scope="module")
def cfg():
    return load_config("smoke")


def blind_output(
    sample, count: int, outliers: int = 0, seed: int = 0, channels: int = 16, shared: float = 3.0
):
    """A MatrOutput whose fine correspondences are ``count`` GT pairs of ``sample`` (+ ``outliers``
    wrong ones). Features are learnable leaves: GT pairs share a random direction (scaled by
    ``shared``) plus noise, so the Sinkhorn plan concentrates on them. Returns
    ``(out, img, pcd)``."""
    g = torch.Generator().manual_seed(seed)
    h, w = sample.depth.shape
    sel = torch.randperm(sample.corr_indices.numel(), generator=g)[: count + outliers]
    pix = sample.corr_pixels[sel]
    pt_idx = sample.corr_indices[sel].clone()
    pt_idx[count:] = pt_idx[count:].roll(1)  # outliers: wrong points
    flat_pix = pix[:, 1] * w + pix[:, 0]
    common = shared * torch.randn(count + outliers, channels, generator=g)
    img = torch.zeros(channels, h * w)
    img[:, flat_pix] = (common + torch.randn(count + outliers, channels, generator=g)).t()
    pcd = torch.randn(sample.points.shape[0], channels, generator=g)
    pcd[pt_idx[:count]] = common[:count] + torch.randn(count, channels, generator=g)
    img = img.reshape(channels, h, w).requires_grad_()
    pcd = pcd.requires_grad_()
    img_u = torch.nn.functional.normalize(img, dim=0)
    pcd_u = torch.nn.functional.normalize(pcd, dim=1)
    scores = 0.5 * ((img_u.flatten(1)[:, flat_pix].t() * pcd_u[pt_idx]).sum(1) + 1)
    empty = torch.zeros(0)
    out = MatrOutput(
        img_feats_c=empty,
        img_patch_masks=empty,
        patch_grid=None,
        pcd_feats_c=empty,
        pcd_points_c=empty,
        pcd_patch_indices=empty,
        pcd_patch_point_masks=empty,
        pcd_patch_masks=empty,
        img_feats_f=img_u,
        pcd_feats_f=pcd_u,
        patch_corr_img=empty,
        patch_corr_pcd=empty,
        patch_corr_distances=empty,
        corr_pixels=pix.float(),
        corr_points=sample.points[pt_idx],
        corr_pixel_indices=flat_pix,
        corr_point_indices=pt_idx,
        corr_scores=scores,
    )
    return out, img, pcd


def test_select_keypoints_distinct_best_first_and_capped(cfg):
    sample = synthetic_pair(cfg)
    out, _, _ = blind_output(sample, 20, outliers=5)
    # a second match of one pixel and of one point, with a lower score: still one keypoint each
    out.corr_pixel_indices = torch.cat([out.corr_pixel_indices, out.corr_pixel_indices[:1]])
    out.corr_point_indices = torch.cat([out.corr_point_indices, out.corr_point_indices[1:2]])
    out.corr_scores = torch.cat([out.corr_scores, torch.tensor([-1.0])])
    kp = select_keypoints(out, sample.points, "matches")
    assert kp.sizes == (25, 25)
    assert len(set(kp.pixel_indices.tolist())) == 25 and len(set(kp.point_indices.tolist())) == 25
    _, w = sample.depth.shape
    assert torch.equal(kp.pixels[:, 1].long() * w + kp.pixels[:, 0].long(), kp.pixel_indices)
    torch.testing.assert_close(kp.img_feats, out.img_feats_f.flatten(1)[:, kp.pixel_indices].t())
    torch.testing.assert_close(kp.pcd_feats, out.pcd_feats_f[kp.point_indices])
    torch.testing.assert_close(kp.points, sample.points[kp.point_indices])
    capped = select_keypoints(out, sample.points, "matches", max_keypoints=5)
    top = torch.topk(out.corr_scores[:25].detach(), 5).indices
    assert set(capped.pixel_indices.tolist()) == set(out.corr_pixel_indices[top].tolist())
    empty = copy.copy(out)
    empty.corr_pixel_indices = empty.corr_point_indices = torch.zeros(0, dtype=torch.long)
    empty.corr_scores = torch.zeros(0)
    assert select_keypoints(empty, sample.points, "matches").sizes == (0, 0)
