"""Matr + MatrLoss end to end on a tiny synthetic pair: a camera inside a box room, GT from
projection."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.data.batch import PairSample, collate
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import (
    apply_transform,
    backproject,
    inverse_transform,
    make_transform,
    project,
)
from mincd_bench.losses import MatrLoss
from mincd_bench.models.matr import Matr, MatrOutput
from mincd_bench.models.pyramid import PyramidTransform, calibrate_neighbor_limits, pyramid_params

ROOM = torch.tensor([0.7, 0.5, 1.0])  # half-extents in x, y; far wall at z = 1.0 (camera frame)


def _rotation(axis, angle):
    axis = torch.tensor(axis, dtype=torch.float32)
    axis = axis / axis.norm()
    k = torch.tensor([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return torch.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _box_depth(uv, intrinsics):
    """Depth (z) where the pixel rays from the origin leave the box room."""
    rays = backproject(uv, torch.ones(len(uv)), intrinsics)  # z = 1
    t = torch.full((len(uv),), float(ROOM[2]))
    for axis in (0, 1):
        d = rays[:, axis].abs().clamp(min=1e-9)
        t = torch.minimum(t, ROOM[axis] / d)
    return t


def synthetic_pair(cfg, seed=0, num_points=400, inputs="matr"):
    """A box-room pair. ``inputs="paper"``: the image is
    :func:`~mincd_bench.data.inputs.paper_image` of an RGB texture (its luminance, rounded to uint8,
    is ``image_u8``) with the depth's normals, the points' features
    :func:`~mincd_bench.data.inputs.paper_point_feats` of their pixels' colours and normals."""
    g = torch.Generator().manual_seed(seed)
    h, w = cfg.data.image_size
    k = torch.tensor([[0.7 * w, 0, (w - 1) / 2], [0, 0.7 * w, (h - 1) / 2], [0, 0, 1.0]])
    v, u = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    uv = torch.stack([u, v], -1).reshape(-1, 2)
    depth = _box_depth(uv.float(), k)
    cam = backproject(uv.float(), depth, k)
    texture = torch.sin(11 * cam[:, 0]) * torch.cos(7 * cam[:, 1]) + torch.sin(
        5 * cam[:, 2] + 3 * cam[:, 0]
    )
    image = ((texture - texture.min()) / (texture.max() - texture.min())).reshape(1, h, w)
    sel = torch.randperm(h * w, generator=g)[:num_points]
    cloud_to_camera = make_transform(
        _rotation([1.0, 2.0, 0.5], 0.3), torch.tensor([0.05, -0.02, 0.1])
    )
    points = apply_transform(cam[sel], inverse_transform(cloud_to_camera))
    image, image_u8, feats = (
        image - image.mean(),
        (image[0] * 255).to(torch.uint8),
        torch.ones(num_points, 1),
    )
    if inputs == "paper":
        image, image_u8, feats = _paper_inputs(
            cam, depth.reshape(h, w), k, texture, sel, cloud_to_camera
        )
    return PairSample(
        image=image,
        image_u8=image_u8,
        depth=depth.reshape(h, w),
        points=points,
        feats=feats,
        intrinsics=k,
        cloud_to_camera=cloud_to_camera,
        corr_pixels=uv[sel],
        corr_indices=torch.arange(num_points),
        scene="box",
        dataset="test",
        pair_id=f"box-{seed}",
        overlap=1.0,
    )


def _paper_inputs(cam, depth, k, texture, sel, cloud_to_camera):
    """``(image (6, H, W), grey uint8 (H, W), point features (N, 7))`` of the paper's inputs."""
    import cv2
    import numpy as np

    from mincd_bench.data.inputs import paper_image, paper_point_feats
    from mincd_bench.data.normals import depth_normals

    h, w = depth.shape
    unit = lambda t: (t - t.min()) / (t.max() - t.min())  # noqa: E731
    channels = [
        unit(texture),
        unit(torch.cos(9 * cam[:, 1] + 2 * cam[:, 2])),
        unit(torch.sin(6 * cam[:, 0] * cam[:, 2])),
    ]
    rgb = (torch.stack(channels, -1).reshape(h, w, 3) * 255).round().to(torch.uint8).numpy()
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    normals = depth_normals(depth.numpy(), k.numpy())
    cloud_normals = normals.reshape(-1, 3)[sel.numpy()] @ cloud_to_camera[:3, :3].numpy().astype(
        np.float64
    )  # R^T n
    feats = paper_point_feats(rgb.reshape(-1, 3)[sel.numpy()], cloud_normals)
    return (
        torch.from_numpy(paper_image(rgb, gray, normals)),
        torch.from_numpy(gray),
        torch.from_numpy(feats),
    )


def _batch(cfg, seeds):
    samples = [synthetic_pair(cfg, s) for s in seeds]
    stages, voxel, radius = pyramid_params(cfg.model.point)
    limits = calibrate_neighbor_limits([s.points for s in samples], stages, voxel, radius)
    transform = PyramidTransform.from_config(cfg.model.point, limits)
    return collate([transform(s) for s in samples])


@pytest.fixture(scope="module")
def cfg():
    return load_config("smoke")


def test_synthetic_pair_is_consistent(cfg):
    s = synthetic_pair(cfg)
    pix, z = project(apply_transform(s.points, s.cloud_to_camera), s.intrinsics)
    torch.testing.assert_close(pix, s.corr_pixels.float(), atol=1e-3, rtol=0)
    torch.testing.assert_close(
        z, s.depth[s.corr_pixels[:, 1], s.corr_pixels[:, 0]], atol=1e-5, rtol=0
    )


def test_forward_backward_end_to_end(cfg):
    torch.manual_seed(0)
    cfg = copy.deepcopy(cfg)
    # untrained features rarely pass 0.75: keep every mutual top-k match
    cfg.model.matching.fine_threshold = 0.0
    model = Matr(cfg)
    batch = _batch(cfg, [0])
    outs = model(batch)
    assert len(outs) == 1 and isinstance(outs[0], MatrOutput)
    out = outs[0]
    h, w = cfg.data.image_size
    n = batch.points[0].shape[0]
    m = batch.extras["pyramid"][0].points[-1].shape[0]
    p = sum(a * b for a, b in cfg.model.matching.patch_scales)
    d = cfg.model.transformer.output_dim
    c = cfg.model.image.fine_channels
    assert out.img_feats_c.shape == (p, d) and out.pcd_feats_c.shape == (m, d)
    assert out.img_feats_f.shape == (c, h, w) and out.pcd_feats_f.shape == (n, c)
    torch.testing.assert_close(out.img_feats_c.norm(dim=1), torch.ones(p))
    torch.testing.assert_close(out.img_feats_f.norm(dim=0), torch.ones(h, w))
    assert out.pcd_patch_indices.shape[0] == m and out.pcd_patch_masks.any()
    q = out.patch_corr_img.numel()
    assert q > 0 and out.patch_corr_pcd.shape == out.patch_corr_distances.shape == (q,)
    assert (
        out.pcd_patch_masks[out.patch_corr_pcd].all()
        and out.img_patch_masks[out.patch_corr_img].all()
    )
    kk = out.corr_scores.numel()
    assert kk > 0 and out.corr_pixels.shape == (kk, 2) and out.corr_points.shape == (kk, 3)
    flat = out.corr_pixels[:, 1].long() * w + out.corr_pixels[:, 0].long()
    assert torch.equal(flat, out.corr_pixel_indices)
    assert torch.equal(out.corr_points, batch.points[0][out.corr_point_indices])
    assert (
        len(set(zip(flat.tolist(), out.corr_point_indices.tolist(), strict=False))) == kk
    )  # no duplicates
    want = 0.5 * (
        (out.img_feats_f.flatten(1)[:, flat].t() * out.pcd_feats_f[out.corr_point_indices]).sum(1)
        + 1
    )
    torch.testing.assert_close(out.corr_scores, want)
    assert out.corr_scores.requires_grad  # differentiable weights for the pose-loss variants
    # every match lies inside a matched patch pair: its pixel in the image patch, its point in the
    # node's patch
    grid = out.patch_grid
    pairs = set()
    for level, pos, local in grid.split(out.patch_corr_img):
        for j, loc in zip(pos.tolist(), local.tolist(), strict=False):
            members = set(grid.pixel_indices[level][loc].tolist())
            pts = set(out.pcd_patch_indices[out.patch_corr_pcd[j]].tolist())
            pairs |= {
                (a, b)
                for a, b in zip(flat.tolist(), out.corr_point_indices.tolist(), strict=False)
                if a in members and b in pts
            }
    assert len(pairs) == kk
    gt = out.gt_overlaps
    assert gt is not None and gt.img_indices.numel() > 0  # the GT pose gives overlapping patches
    assert (gt.img_overlaps > 0).all() and (gt.pcd_overlaps <= 1).all()
    assert (gt.img_indices < p).all() and (gt.pcd_indices < m).all()

    losses = MatrLoss(cfg)(outs, batch)
    assert set(losses) == {"loss", "coarse_loss", "fine_loss"}
    assert all(torch.isfinite(v) for v in losses.values())
    assert losses["coarse_loss"] > 0 and losses["fine_loss"] > 0
    torch.testing.assert_close(losses["loss"], losses["coarse_loss"] + losses["fine_loss"])
    losses["loss"].backward()
    for part in ("image_backbone", "point_backbone", "transformer", "patch_pyramid"):
        grads = [p.grad for p in getattr(model, part).parameters()]
        assert all(g is not None for g in grads), part
        assert sum(float(g.abs().sum()) for g in grads) > 0, part


def test_batch_of_two_and_a_loss_without_gt(cfg):
    torch.manual_seed(0)
    model = Matr(cfg).eval()
    batch = _batch(cfg, [1, 2])
    with torch.no_grad():
        outs = model(batch)
        # the second sample alone gives the same predictions as inside the batch
        alone = model(_batch(cfg, [2]))[0]
    assert len(outs) == 2 and all(o.gt_overlaps is not None for o in outs)
    torch.testing.assert_close(alone.img_feats_c, outs[1].img_feats_c, atol=1e-5, rtol=1e-4)
    assert torch.equal(alone.patch_corr_img, outs[1].patch_corr_img)
    with pytest.raises(InputError, match="GT patch overlaps"):  # an output built without them
        MatrLoss(cfg)([replace(o, gt_overlaps=None) for o in outs], batch)


def test_config_errors(cfg):
    bad = load_config("smoke", ["model.matching.patch_scales=[[6, 8], [2, 4]]"])
    with pytest.raises(InputError, match="patch_scales"):
        Matr(bad)
    bad = load_config("smoke", ["model.image.fine_channels=7"])
    with pytest.raises(InputError, match="fine_channels"):
        Matr(bad)
    model = Matr(cfg)
    batch = _batch(cfg, [0])
    batch.extras.pop("pyramid")
    with pytest.raises(InputError, match="pyramid"):
        model(batch)
