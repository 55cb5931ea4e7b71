"""Rigid transforms and the pinhole camera: round trips, numpy = torch, gradcheck (float64) and
shape checks."""

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import (
    apply_transform,
    backproject,
    depth_to_points,
    inverse_transform,
    make_transform,
    project,
    scale_intrinsics,
)


def _pose(rng):
    import cv2

    return make_transform(cv2.Rodrigues(rng.normal(size=3))[0], rng.normal(size=3))


def test_transform_inverse_project_backproject_round_trip():
    rng = np.random.default_rng(0)
    t = _pose(rng)
    pts = rng.uniform(-1, 1, (50, 3))
    assert np.allclose(apply_transform(apply_transform(pts, t), inverse_transform(t)), pts)
    assert np.allclose(apply_transform(pts, t), pts @ t[:3, :3].T + t[:3, 3])
    k = np.array([[500.0, 0.0, 320.0], [0.0, 510.0, 240.0], [0.0, 0.0, 1.0]])
    cam = pts + [0, 0, 3]
    pix, z = project(cam, k)
    assert np.allclose(backproject(pix, z, k), cam)
    # torch and batched inputs give the same numbers
    tt = torch.from_numpy(np.stack([t, t]))
    assert torch.allclose(
        apply_transform(torch.from_numpy(np.stack([pts, pts])), tt)[1],
        torch.from_numpy(apply_transform(pts, t)),
    )


def test_depth_to_points_and_scaled_intrinsics():
    k = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    depth = np.zeros((48, 64))
    depth[10, 20] = 2.0
    pts, pix = depth_to_points(depth, k)
    assert pix.tolist() == [[20, 10]] and np.allclose(
        pts, [[(20 - 31.5) / 50, (10 - 23.5) / 50, 2.0]]
    )
    half = scale_intrinsics(k, 0.5, 0.5)
    # pixel centres: u' = (u + 0.5) * 0.5 - 0.5 maps the image centre to the new centre
    assert (
        np.isclose(half[0, 2], 15.5)
        and np.isclose(half[1, 2], 11.5)
        and np.isclose(half[0, 0], 50.0)
    )


def _inputs(seed=0):
    """float64 leaves: points ``(2, 5, 3)`` ahead of the camera, a pose ``(2, 4, 4)``, K, pixels
    with depths."""
    g = torch.Generator().manual_seed(seed)
    points = torch.rand(2, 5, 3, generator=g) + torch.tensor([0.0, 0.0, 2.0])
    rotation = torch.linalg.qr(torch.randn(2, 3, 3, generator=g))[0]
    transform = make_transform(rotation, torch.randn(2, 3, generator=g))
    k = torch.tensor([[500.0, 0.0, 320.0], [0.0, 510.0, 240.0], [0.0, 0.0, 1.0]])
    pixels = torch.rand(2, 5, 2, generator=g) * torch.tensor([640.0, 480.0])
    depth = 1.0 + torch.rand(2, 5, generator=g)
    return points, rotation, transform, k, pixels, depth


GRADCHECKS = {
    "apply_transform": lambda p, r, t, k, u, d: (apply_transform, (p, t)),
    "inverse_transform": lambda p, r, t, k, u, d: (inverse_transform, (t,)),
    "make_transform": lambda p, r, t, k, u, d: (make_transform, (r, t[:, :3, 3])),
    "project": lambda p, r, t, k, u, d: (project, (p, k)),
    "backproject": lambda p, r, t, k, u, d: (backproject, (u, d, k)),
    "scale_intrinsics": lambda p, r, t, k, u, d: (lambda kk: scale_intrinsics(kk, 0.5, 0.25), (k,)),
}


@pytest.mark.parametrize("name", GRADCHECKS)
def test_gradcheck(name):
    fn, args = GRADCHECKS[name](*_inputs())
    assert gradcheck(fn, tuple(a.detach().clone().requires_grad_() for a in args))


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda: apply_transform(torch.zeros(5, 2), torch.eye(4)),
            r"apply_transform: points must be \(\.\.\., N, 3\), got shape \(5, 2\)",
        ),
        (
            lambda: apply_transform(torch.zeros(5, 3), torch.eye(3)),
            r"apply_transform: transform must be \(\.\.\., 4, 4\), got shape \(3, 3\)",
        ),
        (
            lambda: apply_transform(np.zeros(3), np.eye(4)),
            r"apply_transform: points must be \(\.\.\., N, 3\), got shape \(3,\)",
        ),
        (
            lambda: inverse_transform(torch.eye(3)),
            r"inverse_transform: transform must be \(\.\.\., 4, 4\), got shape \(3, 3\)",
        ),
        (
            lambda: make_transform(torch.eye(4), torch.zeros(3)),
            r"make_transform: rotation must be \(\.\.\., 3, 3\), got shape \(4, 4\)",
        ),
        (
            lambda: make_transform(np.eye(3), np.zeros(4)),
            r"make_transform: translation must be \(\.\.\., 3\), got shape \(4,\)",
        ),
        (
            lambda: project(torch.zeros(5, 4), torch.eye(3)),
            r"project: points_cam must be \(\.\.\., N, 3\), got shape \(5, 4\)",
        ),
        (
            lambda: project(torch.zeros(5, 3), torch.eye(4)),
            r"project: intrinsics must be \(\.\.\., 3, 3\), got shape \(4, 4\)",
        ),
        (
            lambda: backproject(torch.zeros(5, 3), torch.ones(5), torch.eye(3)),
            r"backproject: pixels must be \(\.\.\., N, 2\), got shape \(5, 3\)",
        ),
        (
            lambda: backproject(torch.zeros(5, 2), torch.ones(4), torch.eye(3)),
            r"backproject: depth must be \(\.\.\., 5\), got shape \(4,\)",
        ),
        (
            lambda: backproject(np.zeros((5, 2)), np.ones(5), np.eye(2)),
            r"backproject: intrinsics must be \(\.\.\., 3, 3\), got shape \(2, 2\)",
        ),
        (
            lambda: depth_to_points(np.ones((1, 4, 4)), np.eye(3)),
            r"depth_to_points: depth must be \(H, W\), got shape \(1, 4, 4\)",
        ),
        (
            lambda: depth_to_points(np.ones((4, 4)), np.eye(3)[None]),
            r"depth_to_points: intrinsics must be \(3, 3\), got shape \(1, 3, 3\)",
        ),
        (
            lambda: scale_intrinsics(np.eye(4), 0.5, 0.5),
            r"scale_intrinsics: intrinsics must be \(\.\.\., 3, 3\), got shape \(4, 4\)",
        ),
    ],
)
def test_shape_errors_name_the_expected_shape(call, message):
    with pytest.raises(InputError, match=r"^geometry\.camera\." + message + "$"):
        call()
