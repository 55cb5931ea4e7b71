"""Pose losses: Eq. (4) and BPnPNet's total loss against known poses, gradients, degenerate
input."""

from __future__ import annotations

import math

import pytest
import torch

from mincd_bench.errors import InputError
from mincd_bench.geometry.se3 import se3_exp
from mincd_bench.losses.pose import (
    bpnp_losses,
    correspondence_probability_loss,
    diffpnp_pose_loss,
    pose_matrix_error,
    pose_twist_error,
    rotation_angle_error,
    translation_error,
)


def _pose(xi):
    return se3_exp(torch.tensor(xi, dtype=torch.float64))


def test_eq4_zero_at_gt_and_known_values():
    gt = torch.stack(
        [_pose([0.1, -0.2, 0.3, 0.5, 0.1, 2.0]), _pose([0.0, 0.4, 0.0, -0.1, 0.2, 1.0])]
    )
    assert diffpnp_pose_loss(gt, gt).item() == 0.0
    assert diffpnp_pose_loss(gt, gt, form="twist").item() == pytest.approx(0.0, abs=1e-20)
    # a pure rotation by theta about z: ||R - I||_F^2 = 8 sin^2(theta / 2); twist form theta^2
    theta = 0.3
    rot = _pose([0, 0, theta, 0, 0, 0])[None]
    eye = torch.eye(4, dtype=torch.float64)[None]
    assert pose_matrix_error(rot, eye).item() == pytest.approx(
        8 * math.sin(theta / 2) ** 2, rel=1e-12
    )
    assert pose_twist_error(rot, eye).item() == pytest.approx(theta**2, rel=1e-12)
    # a pure translation: both forms give ||dt||^2
    shift = eye.clone()
    shift[0, :3, 3] = torch.tensor([0.3, -0.4, 1.2], dtype=torch.float64)
    assert pose_matrix_error(shift, eye).item() == pytest.approx(0.09 + 0.16 + 1.44, rel=1e-12)
    assert pose_twist_error(shift, eye).item() == pytest.approx(0.09 + 0.16 + 1.44, rel=1e-12)
    # alpha scales, the batch mean divides by B, invalid samples add 0
    pred = torch.cat([shift, eye])
    gts = torch.cat([eye, eye])
    assert diffpnp_pose_loss(pred, gts, alpha=2.0).item() == pytest.approx(1.69, rel=1e-12)
    assert diffpnp_pose_loss(pred, gts, torch.tensor([False, True])).item() == 0.0
    assert diffpnp_pose_loss(pred, gts, max_error=1.0).item() == pytest.approx(0.5, rel=1e-12)


def test_eq4_invalid_sample_never_leaks_nan():
    pred = torch.full((2, 4, 4), float("nan"), dtype=torch.float64, requires_grad=True)
    gt = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    loss = diffpnp_pose_loss(pred, gt, torch.tensor([False, False]))
    loss.backward()
    assert loss.item() == 0.0 and torch.isfinite(pred.grad).all() and pred.grad.abs().sum() == 0


def test_eq4_gradcheck_both_forms():
    gt = _pose([0.2, 0.1, -0.3, 0.1, 0.2, 1.5])[None]
    xi = torch.tensor([[0.25, 0.05, -0.2, 0.0, 0.3, 1.4]], dtype=torch.float64, requires_grad=True)
    for form in ("matrix", "twist"):
        assert torch.autograd.gradcheck(
            lambda x, form=form: diffpnp_pose_loss(se3_exp(x), gt, form=form), (xi,)
        )


def test_pose_input_errors():
    with pytest.raises(InputError, match="pose_form"):
        diffpnp_pose_loss(torch.eye(4)[None], torch.eye(4)[None], form="quaternion")
    with pytest.raises(InputError, match="pose_matrix_error"):
        pose_matrix_error(torch.eye(4)[None], torch.eye(4)[None].expand(2, 4, 4))
    with pytest.raises(InputError, match="valid"):
        diffpnp_pose_loss(torch.eye(4)[None], torch.eye(4)[None], torch.tensor([True, False]))
    with pytest.raises(InputError, match="correspondence_probability_loss"):
        correspondence_probability_loss(torch.ones(1, 2, 3), torch.ones(1, 3, 2))


def test_rotation_and_translation_errors_with_finite_gradients_at_zero():
    r = _pose([0.3, -0.1, 0.2, 0, 0, 0])[None, :3, :3]
    theta = torch.tensor([[0.3, -0.1, 0.2]], dtype=torch.float64).norm()
    assert rotation_angle_error(r, torch.eye(3, dtype=torch.float64)[None]).item() == pytest.approx(
        theta.item(), rel=1e-12
    )
    near_pi = _pose([0, math.pi - 1e-6, 0, 0, 0, 0])[None, :3, :3]
    assert rotation_angle_error(
        near_pi, torch.eye(3, dtype=torch.float64)[None]
    ).item() == pytest.approx(math.pi - 1e-6, abs=1e-9)
    xi = torch.zeros(1, 6, dtype=torch.float64, requires_grad=True)
    t = se3_exp(xi)
    (
        rotation_angle_error(t[:, :3, :3], torch.eye(3, dtype=torch.float64)[None])
        + translation_error(t[:, :3, 3], torch.zeros(1, 3, dtype=torch.float64))
    ).sum().backward()
    assert torch.isfinite(xi.grad).all()


def test_bpnp_correspondence_term_bounds_and_values():
    c = torch.eye(3)[None]
    assert correspondence_probability_loss(c / 3, c).item() == pytest.approx(
        -1.0
    )  # all mass on GT pairs
    off = (1 - c) / 6
    assert correspondence_probability_loss(off, c).item() == pytest.approx(1.0)  # none on GT pairs
    uniform = torch.full((1, 3, 3), 1 / 9)
    assert correspondence_probability_loss(uniform, c).item() == pytest.approx(1 - 2 / 3)


def test_bpnp_total_loss_warmup_clips_and_zero_at_gt():
    c = torch.eye(4, dtype=torch.float64)[None]
    p = (c / 4).requires_grad_()
    gt = _pose([0.1, 0.2, 0.3, 0.0, 0.1, 2.0])[None]
    warm = bpnp_losses(p, c, None, gt)
    assert set(warm) == {"total", "correspondence"} and warm["total"].item() == pytest.approx(-1.0)
    at_gt = bpnp_losses(p, c, gt, gt, gamma=1.0)
    assert at_gt["rotation"].item() == pytest.approx(0.0, abs=1e-9) and at_gt[
        "translation"
    ].item() == pytest.approx(0.0, abs=1e-9)
    far = gt.clone()
    far[:, :3, :3] = _pose([0, 0, 3.0, 0, 0, 0])[None, :3, :3] @ gt[:, :3, :3]
    far[:, :3, 3] += torch.tensor([3.0, 0.0, 0.0], dtype=torch.float64)
    out = bpnp_losses(p, c, far, gt, gamma=0.5)
    assert out["rotation"].item() == pytest.approx(math.pi / 2)  # clipped at pi / 2
    assert out["translation"].item() == pytest.approx(1.0)  # clipped at 1 m
    assert out["total"].item() == pytest.approx(-1.0 + 0.5 * (math.pi / 2 + 1.0))
    small = gt.clone()
    small[:, :3, 3] += torch.tensor([0.0, 0.2, 0.0], dtype=torch.float64)
    out = bpnp_losses(p, c, small, gt, valid=torch.tensor([False]))
    assert out["translation"].item() == 0.0
    out = bpnp_losses(p, c, small, gt)
    assert out["translation"].item() == pytest.approx(0.2)
    out["total"].backward()
    assert torch.isfinite(p.grad).all()
