"""Random, realistic PnP problems for the PnP-layer tests (7-Scenes-like camera, points 1-5 m
ahead)."""

from __future__ import annotations

import math

import torch

from mincd_bench.geometry.camera import apply_transform, backproject, inverse_transform, project
from mincd_bench.geometry.se3 import so3_exp

K = torch.tensor([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
SIZE = torch.tensor([640.0, 480.0], dtype=torch.float64)


def random_problems(b, n, *, noise=0.0, outliers=0.0, planar=False, seed=0):
    """``(points (B, N, 3) cloud frame, pixels (B, N, 2), cloud_to_camera (B, 4, 4), outlier mask
    (B, N))``.

    Pixels uniform in a 640 x 480 image, depths uniform in [1, 5] m (``planar``: on a random plane
    about 3 m away); random rotation (angle up to pi) and translation; Gaussian pixel noise
    (``noise`` px) and a share ``outliers`` of pixels replaced by uniform random ones.
    """
    g = torch.Generator().manual_seed(seed)
    uv = torch.rand(b, n, 2, generator=g, dtype=torch.float64) * SIZE
    if planar:
        normal = torch.nn.functional.normalize(
            torch.randn(b, 3, generator=g, dtype=torch.float64) * 0.3
            + torch.tensor([0, 0, 1.0], dtype=torch.float64),
            dim=-1,
        )
        ray = backproject(uv, torch.ones(b, n, dtype=torch.float64), K)
        depth = 3.0 / (ray @ normal[..., None])[..., 0]
    else:
        depth = 1 + 4 * torch.rand(b, n, generator=g, dtype=torch.float64)
    cam = backproject(uv, depth, K)
    axis = torch.nn.functional.normalize(
        torch.randn(b, 3, generator=g, dtype=torch.float64), dim=-1
    )
    angle = math.pi * torch.rand(b, 1, generator=g, dtype=torch.float64)
    pose = torch.eye(4, dtype=torch.float64).repeat(b, 1, 1)
    pose[:, :3, :3] = so3_exp(axis * angle)
    pose[:, :3, 3] = torch.randn(b, 3, generator=g, dtype=torch.float64)
    points = apply_transform(cam, inverse_transform(pose))
    pixels, _ = project(cam, K)
    pixels = pixels + noise * torch.randn(pixels.shape, generator=g, dtype=torch.float64)
    mask = torch.rand(b, n, generator=g, dtype=torch.float64) < outliers
    pixels = torch.where(
        mask[..., None], torch.rand(b, n, 2, generator=g, dtype=torch.float64) * SIZE, pixels
    )
    return points, pixels, pose, mask


def pose_errors(estimate, truth):
    """``(rotation error (B,) radians, translation error (B,) metres)``."""
    rel = estimate[:, :3, :3].transpose(1, 2) @ truth[:, :3, :3]
    cos = ((rel.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
    sin = (
        torch.stack(
            [rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]],
            -1,
        ).norm(dim=-1)
        / 2
    )
    return torch.atan2(sin, cos), (estimate[:, :3, 3] - truth[:, :3, 3]).norm(dim=-1)
