"""L_Chamfer (Eq. 11): zero at the GT pose, positive away from it, by hand, gradcheck, empty
cases."""

from __future__ import annotations

import pytest
import torch

from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, backproject, inverse_transform
from mincd_bench.geometry.se3 import se3_exp
from mincd_bench.losses.chamfer import projected_chamfer_loss

K = torch.tensor([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]], dtype=torch.float64)
XI_GT = torch.tensor([0.05, -0.1, 0.02, 0.1, -0.05, 0.2], dtype=torch.float64)


def _scene(m=12, seed=0):
    """2D keypoints and their 3D points (cloud frame) under the GT pose se3_exp(XI_GT)."""
    g = torch.Generator().manual_seed(seed)
    pix = torch.rand(m, 2, generator=g, dtype=torch.float64) * torch.tensor(
        [63.0, 47.0], dtype=torch.float64
    )
    depth = 1.0 + torch.rand(m, generator=g, dtype=torch.float64)
    points = apply_transform(backproject(pix, depth, K), inverse_transform(se3_exp(XI_GT)))
    return pix, points


def test_zero_at_gt_pose_positive_elsewhere():
    pix, points = _scene()
    assert float(projected_chamfer_loss(pix, points, se3_exp(XI_GT), K)) == pytest.approx(
        0.0, abs=1e-16
    )
    for delta in ([0.02, 0, 0, 0, 0, 0], [0, 0, 0, 0.03, 0, 0], [0, 0, 0, 0, 0, -0.1]):
        wrong = se3_exp(XI_GT + torch.tensor(delta, dtype=torch.float64))
        assert float(projected_chamfer_loss(pix, points, wrong, K)) > 1e-3
        assert (
            float(projected_chamfer_loss(pix, points, wrong, K, squared=False, reduction="mean"))
            > 1e-3
        )


def test_by_hand_sum_of_squares_and_official_mean():
    t = torch.eye(4, dtype=torch.float64)
    kp = torch.tensor(
        [[31.5, 23.5], [34.5, 27.5]], dtype=torch.float64
    )  # principal point, and (+3, +4) px
    pt = torch.tensor([[0.0, 0.0, 2.0]], dtype=torch.float64)  # projects to the principal point
    # 2D -> 3D: 0 + 25; 3D -> 2D: 0
    assert float(projected_chamfer_loss(kp, pt, t, K)) == pytest.approx(25.0)
    # official: mean of unsquared per direction: (0 + 5) / 2 + 0
    assert float(
        projected_chamfer_loss(kp, pt, t, K, squared=False, reduction="mean")
    ) == pytest.approx(2.5)


def test_gradcheck_float64_through_the_twist():
    pix, points = _scene(m=6, seed=1)
    xi = (
        XI_GT + torch.tensor([0.01, -0.02, 0.015, 0.02, 0.01, -0.03], dtype=torch.float64)
    ).requires_grad_()
    assert torch.autograd.gradcheck(
        lambda x: projected_chamfer_loss(pix, points, se3_exp(x), K), (xi,)
    )
    assert torch.autograd.gradcheck(
        lambda x: projected_chamfer_loss(
            pix, points, se3_exp(x), K, squared=False, reduction="mean"
        ),
        (xi,),
    )


def test_descends_towards_the_gt_pose():
    pix, points = _scene(m=30, seed=2)
    xi = (
        XI_GT + torch.tensor([0.0, 0.0, 0.0, 0.01, 0.0, 0.0], dtype=torch.float64)
    ).requires_grad_()
    projected_chamfer_loss(pix, points, se3_exp(xi), K).backward()
    assert xi.grad[3] > 0  # the x translation error is pushed back


def test_empty_and_behind_camera_are_zero_with_graph():
    pix, points = _scene()
    xi = XI_GT.clone().requires_grad_()
    t = se3_exp(xi)
    for a, b in ((pix[:0], points), (pix, points[:0])):
        loss = projected_chamfer_loss(a, b, t, K)
        assert float(loss.detach()) == 0.0 and loss.requires_grad
    behind = torch.tensor([[0.0, 0.0, -1.0], [0.1, 0.0, 0.0005]], dtype=torch.float64)
    loss = projected_chamfer_loss(
        pix, behind, torch.eye(4, dtype=torch.float64).requires_grad_(), K
    )
    assert float(loss.detach()) == 0.0 and loss.requires_grad
    # a point behind the camera is left out: the rest gives the same value as without it
    front = projected_chamfer_loss(pix, points, t, K)
    mixed = projected_chamfer_loss(
        pix, torch.cat([points, apply_transform(behind, inverse_transform(t.detach()))]), t, K
    )
    torch.testing.assert_close(front, mixed)
    with pytest.raises(InputError):
        projected_chamfer_loss(pix[:, :1], points, t, K)
