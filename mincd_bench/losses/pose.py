"""Pose losses of the differentiable-PnP variants (+Diff. PnP and +BPnPNet).

Poses are ``cloud_to_camera`` transforms ``(B, 4, 4)`` (``x_cam = R x + t``, metres).

- **Eq. (4)** (+Diff. PnP): ``alpha * ||T_hat - T||_2^2``. ``form="matrix"`` (default) reads the
  norm literally as the squared Frobenius norm of the 4x4 difference,
  ``||R_hat - R||_F^2 + ||t_hat - t||^2`` (= ``8 sin^2(theta / 2) + ||dt||^2``); ``form="twist"`` is
  the squared norm of the twist ``se3_log(T_hat T^-1)`` (radians^2 + metres^2). The paper gives no
  value for alpha.
- **BPnPNet** (Campbell et al., ECCV 2020, official ``lib/losses.py``): the correspondence term
  ``sum_ij (1 - 2 C_ij) P_ij`` in [-1, 1] (P a joint probability matrix summing to 1, C the binary
  GT correspondence matrix) plus ``gamma * (L_rot + L_trans)`` with the geodesic rotation angle
  clipped at ``pi / 2`` (radians) and the translation error ``||t - t_gt||`` clipped at 1 (metres).

Every loss is the mean over the batch's samples; a sample marked invalid (no pose) contributes
exactly 0 and no gradient, so the result is finite whenever its inputs are.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import inverse_transform
from mincd_bench.geometry.se3 import se3_log, vee

POSE_FORMS = ("matrix", "twist")
_TINY = 1e-24


def _check_poses(pred: Tensor, gt: Tensor, where: str) -> None:
    if pred.ndim != 3 or pred.shape[-2:] != (4, 4) or tuple(gt.shape) != tuple(pred.shape):
        raise InputError(
            where,
            f"expected pred and gt of the same shape (B, 4, 4), got {tuple(pred.shape)} "
            f"and {tuple(gt.shape)}",
        )


def pose_matrix_error(pred: Tensor, gt: Tensor) -> Tensor:
    """Squared Frobenius norm of ``pred - gt`` per sample: ``(B, 4, 4) x2 -> (B,)``."""
    _check_poses(pred, gt, "losses.pose.pose_matrix_error")
    return ((pred - gt.to(pred.dtype)) ** 2).sum((-2, -1))


def pose_twist_error(pred: Tensor, gt: Tensor) -> Tensor:
    """``||se3_log(pred gt^-1)||^2`` per sample (rad^2 + m^2): ``(B, 4, 4) x2 -> (B,)``."""
    _check_poses(pred, gt, "losses.pose.pose_twist_error")
    delta = pred @ inverse_transform(gt.to(pred.dtype))
    return (se3_log(delta) ** 2).sum(-1)


def rotation_angle_error(r_pred: Tensor, r_gt: Tensor) -> Tensor:
    """Geodesic angle (radians) between ``(B, 3, 3)`` rotations: ``atan2(|vee(A)|, (tr A - 1) / 2)``
    of ``A = r_pred^T r_gt``; its gradient is finite everywhere (zero at identical rotations)."""
    a = r_pred.transpose(-1, -2) @ r_gt.to(r_pred.dtype)
    s = ((vee(a) ** 2).sum(-1)).clamp_min(_TINY).sqrt()
    c = 0.5 * (a[..., 0, 0] + a[..., 1, 1] + a[..., 2, 2] - 1)
    return torch.atan2(s, c)


def translation_error(t_pred: Tensor, t_gt: Tensor) -> Tensor:
    """``||t_pred - t_gt||`` (metres) of ``(B, 3)`` translations; finite gradient at 0."""
    return (((t_pred - t_gt.to(t_pred.dtype)) ** 2).sum(-1)).clamp_min(_TINY).sqrt()


def _valid_mask(valid: Tensor | None, pred: Tensor) -> Tensor:
    b = pred.shape[0]
    if valid is None:
        return torch.ones(b, dtype=torch.bool, device=pred.device)
    if tuple(valid.shape) != (b,):
        raise InputError("losses.pose", f"valid must have shape ({b},), got {tuple(valid.shape)}")
    return valid.to(device=pred.device, dtype=torch.bool)


def _sanitised(pred: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """``pred`` with invalid samples replaced by ``gt``: their error is 0 and, unlike masking the
    error afterwards, no NaN of an invalid pose reaches the gradient."""
    return torch.where(valid[:, None, None], pred, gt.to(pred.dtype).detach())


def _masked_mean(values: Tensor, valid: Tensor) -> Tensor:
    return torch.where(valid, values, torch.zeros_like(values)).sum() / values.shape[0]


def diffpnp_pose_loss(
    pred: Tensor,
    gt: Tensor,
    valid: Tensor | None = None,
    *,
    alpha: float = 1.0,
    form: str = "matrix",
    max_error: float | None = None,
) -> Tensor:
    """Eq. (4): ``alpha * mean_b ||T_hat_b - T_b||^2`` (see the module docstring for ``form``).

    Args:
        pred: ``(B, 4, 4)`` estimated ``cloud_to_camera`` (differentiable).
        gt: ``(B, 4, 4)`` ground truth.
        valid: ``(B,)`` bool, samples with a pose; the others contribute 0.
        alpha: loss weight of Eq. (4).
        form: ``"matrix"`` (paper, literal) or ``"twist"``.
        max_error: clip each sample's squared error at this value (None: paper, no clip); a clipped
            sample has zero gradient.

    Returns:
        Scalar, finite whenever the valid samples' poses are.
    """
    if form not in POSE_FORMS:
        raise InputError(
            "diffpnp.pose_form", f"expected one of {', '.join(POSE_FORMS)}, got {form!r}"
        )
    mask = _valid_mask(valid, pred)
    pred = _sanitised(pred, gt, mask)
    err = pose_matrix_error(pred, gt) if form == "matrix" else pose_twist_error(pred, gt)
    if max_error is not None:
        err = err.clamp_max(float(max_error))
    return alpha * _masked_mean(err, mask)


def correspondence_probability_loss(probabilities: Tensor, correspondences: Tensor) -> Tensor:
    """BPnPNet's correspondence term per sample: ``sum_ij (1 - 2 C_ij) P_ij``.

    Args:
        probabilities: ``(B, M, N)`` joint correspondence probabilities (each sample sums to 1).
        correspondences: ``(B, M, N)`` binary GT correspondence matrix C.

    Returns:
        ``(B,)`` in [-1, 1]: -1 when all mass lies on GT pairs, +1 when none does.
    """
    if probabilities.ndim != 3 or tuple(correspondences.shape) != tuple(probabilities.shape):
        raise InputError(
            "losses.pose.correspondence_probability_loss",
            f"expected P and C of the same shape (B, M, N), got {tuple(probabilities.shape)} "
            f"and {tuple(correspondences.shape)}",
        )
    c = correspondences.to(probabilities.dtype)
    return ((1.0 - 2.0 * c) * probabilities).sum((-2, -1))


def bpnp_losses(
    probabilities: Tensor,
    correspondences: Tensor,
    pred: Tensor | None,
    gt: Tensor,
    valid: Tensor | None = None,
    *,
    gamma: float = 1.0,
    max_rotation: float = math.pi / 2,
    max_translation: float = 1.0,
) -> dict[str, Tensor]:
    """BPnPNet's total loss ``L_corr + gamma (L_rot + L_trans)`` (official ``TotalLoss``).

    Args:
        probabilities, correspondences: ``(B, M, N)`` P and C (see
            :func:`correspondence_probability_loss`).
        pred: ``(B, 4, 4)`` poses from the PnP layer, or None before the pose loss starts (warm-up:
            the total is the correspondence term alone, as the official code with ``gamma = 0``).
        gt: ``(B, 4, 4)`` ground truth ``cloud_to_camera``.
        valid: ``(B,)`` samples with a pose (the others add 0 to the pose terms).
        gamma: weight of the pose terms.
        max_rotation: clip of the rotation error (radians; official pi/2).
        max_translation: clip of the translation error (metres; official 1.0).

    Returns:
        ``{"total", "correspondence", "rotation", "translation"}`` scalars (batch means); the pose
        entries are absent when ``pred`` is None.
    """
    corr = correspondence_probability_loss(probabilities, correspondences).mean()
    out = {"correspondence": corr, "total": corr}
    if pred is None:
        return out
    _check_poses(pred, gt, "losses.pose.bpnp_losses")
    gt = gt.to(pred.dtype)
    mask = _valid_mask(valid, pred)
    pred = _sanitised(pred, gt, mask)
    rot = rotation_angle_error(pred[:, :3, :3], gt[:, :3, :3]).clamp_max(max_rotation)
    trans = translation_error(pred[:, :3, 3], gt[:, :3, 3]).clamp_max(max_translation)
    out["rotation"] = _masked_mean(rot, mask)
    out["translation"] = _masked_mean(trans, mask)
    out["total"] = corr + gamma * (out["rotation"] + out["translation"])
    return out
