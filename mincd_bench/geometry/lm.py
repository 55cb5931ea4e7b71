"""The machinery the PnP layers share: Levenberg-Marquardt on SE(3), the implicit gradient, the
result.

Both PnP layers (:func:`mincd_bench.geometry.epnp.solve_pnp`, the reprojection cost of +Diff. PnP;
:func:`mincd_bench.geometry.declarative_pnp.declarative_pnp`, the angular cost of +BPnPNet) minimise
a per-sample cost over ``cloud_to_camera`` with the same parts:

- :func:`lm_on_se3`: batched Levenberg-Marquardt over left perturbations ``se3_exp(delta) T`` of any
  cost given as ``cost_fn`` and ``derivatives_fn`` (gradient and model Hessian at ``delta = 0``);
- :func:`factor_hessian` / :func:`implicit_newton_step`: the exact Hessian at the optimum, factored
  with the per-sample fallbacks, and one Newton step on the autograd graph whose value is the
  optimum and whose gradient is the implicit-function one;
- :class:`PnPStatus` and :class:`PnPResult`: per-sample outcome codes and the typed result;
- the input checks both layers apply (:func:`check_tensors`, :func:`check_finite`,
  :func:`check_nonnegative`, :func:`check_intrinsics`), each an InputError naming the layer.

Everything here runs without gradient (float64) except :func:`implicit_newton_step`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import torch

from mincd_bench.errors import InputError
from mincd_bench.geometry.se3 import se3_exp


class PnPStatus(IntEnum):
    """Per-sample outcome; only OK and HESSIAN_DAMPED carry a (non-zero) gradient.

    The HESSIAN_* codes are only set when a gradient is built (grad mode on, an input requiring
    grad).
    """

    OK = 0  # converged, gradient from the exact Hessian
    HESSIAN_DAMPED = 1  # converged, Hessian not positive definite: gradient from the damped one
    HESSIAN_NOT_PD = 2  # converged, damped Hessian not positive definite either: zero gradient
    MAX_ITERATIONS = 3  # LM hit max_iterations: best iterate returned, zero gradient
    STALLED = 4  # LM damping exceeded its maximum before converging: best iterate, zero gradient
    TOO_FEW_POINTS = 5  # fewer than 4 points with positive weight: identity pose, zero gradient
    DEGENERATE = 6  # collinear / coincident points or no finite EPnP solution: identity pose


@dataclass
class PnPResult:
    """Output of a PnP layer.

    Attributes:
        cloud_to_camera: ``(B, 4, 4)`` caller's dtype.
        converged: ``(B,)`` bool, the optimiser met its tolerance (status OK / HESSIAN_*).
        cost: ``(B,)`` final value of the layer's cost (``inf`` where no pose was found).
        iterations: ``(B,)`` int64, optimiser iterations used.
        status: ``(B,)`` int64 :class:`PnPStatus` codes.
    """

    cloud_to_camera: torch.Tensor
    converged: torch.Tensor
    cost: torch.Tensor
    iterations: torch.Tensor
    status: torch.Tensor


# --------------------------------------------------------------------------------------------
# Levenberg-Marquardt on SE(3)


def lm_on_se3(
    pose: torch.Tensor,
    cost_fn,
    derivatives_fn,
    *,
    depth_scale: torch.Tensor,
    max_iterations: int,
    xtol: float,
    active: torch.Tensor | None = None,
    cost_magnitude_fn=None,
    lambda_init: float = 1e-3,
    lambda_max: float = 1e10,
    reuse_derivatives: bool = True,
):
    """Generic batched Levenberg-Marquardt over left perturbations ``se3_exp(delta) T`` (no
    gradient).

    Args:
        pose: ``(B, 4, 4)`` start.
        cost_fn: ``pose -> (B,)``.
        derivatives_fn: ``pose -> (grad (B, 6), hess (B, 6, 6))`` at ``delta = 0`` (any symmetric
            model Hessian; indefinite ones are handled by rejecting non-PD damped systems).
        depth_scale: ``(B,)`` typical point distance, to make the translation step relative.
        cost_magnitude_fn: ``cost -> (B,)`` size of the summed terms (default ``|cost|``), for the
            rounding-noise floor below which costs are not compared.
        reuse_derivatives: after an iteration that accepted no step (every pose as it was), reuse
            the derivatives instead of recomputing them (the same values; False: recompute every
            iteration).

    Each sample accepts a step iff its cost does not increase or the model's predicted decrease is
    below 16 ulps of ``cost_magnitude_fn(cost)`` (lambda / 10), else rejects it (lambda * 10); it
    stops when a step proposed with lambda < 1 is below ``xtol`` (``|omega| + |v| / depth_scale``,
    converged) or lambda exceeds ``lambda_max``.

    Returns:
        ``(pose (B, 4, 4), cost (B,), iterations (B,) int64, status (B,) int64)`` with status OK,
        MAX_ITERATIONS or STALLED (inactive samples keep OK and their input pose).
    """
    b = pose.shape[0]
    dev = pose.device
    active = torch.ones(b, dtype=torch.bool, device=dev) if active is None else active.clone()
    cost = cost_fn(pose)
    lam = torch.full((b,), lambda_init, dtype=pose.dtype, device=dev)
    iters = torch.zeros(b, dtype=torch.long, device=dev)
    status = torch.full((b,), int(PnPStatus.OK), dtype=torch.long, device=dev)
    depth_scale = depth_scale.clamp_min(1e-12)
    magnitude = cost_magnitude_fn or (lambda c: c.abs())
    eye6 = torch.eye(6, dtype=pose.dtype, device=dev)
    # a rejected step leaves every pose as it was: its derivatives are reused, not recomputed
    moved = True
    for _ in range(max_iterations):
        if not active.any():
            break
        if moved:
            grad, hess = derivatives_fn(pose)
        diag = torch.diagonal(hess, dim1=1, dim2=2).abs()
        diag = torch.maximum(diag, 1e-12 * diag.amax(1, keepdim=True)).clamp_min(1e-300)
        system = hess + lam[:, None, None] * torch.diag_embed(diag)
        chol, info = torch.linalg.cholesky_ex(system)
        solvable = (info == 0) & torch.isfinite(grad).all(1)
        chol = torch.where(solvable[:, None, None], chol, eye6)
        step = -torch.cholesky_solve(
            torch.where(solvable[:, None], grad, torch.zeros_like(grad))[..., None], chol
        )[..., 0]
        candidate = se3_exp(step) @ pose
        new_cost = cost_fn(candidate)
        # predicted decrease of the quadratic model: below the cost's rounding level a comparison
        # of costs is only noise, so the (tiny, lightly damped) step is taken on the model's word
        predicted = (
            -(grad * step).sum(1) - 0.5 * (step[:, None, :] @ hess @ step[:, :, None])[:, 0, 0]
        )
        floor = predicted <= 16 * torch.finfo(cost.dtype).eps * magnitude(cost)
        accept = active & solvable & torch.isfinite(new_cost) & ((new_cost <= cost) | floor)
        moved = bool(accept.any()) or not reuse_derivatives
        pose = torch.where(accept[:, None, None], candidate, pose)
        cost = torch.where(accept, new_cost, cost)
        step_norm = step[:, :3].norm(dim=1) + step[:, 3:].norm(dim=1) / depth_scale
        done = (
            active & solvable & (lam < 1) & (step_norm < xtol)
        )  # tiny lightly-damped step: at the optimum
        iters = iters + active.long()
        lam = torch.where(accept, (lam * 0.1).clamp_min(1e-12), lam * 10)
        stalled = active & ~done & (lam > lambda_max)
        status = torch.where(stalled, torch.full_like(status, int(PnPStatus.STALLED)), status)
        active = active & ~done & ~stalled
    status = torch.where(active, torch.full_like(status, int(PnPStatus.MAX_ITERATIONS)), status)
    return pose, cost, iters, status


# --------------------------------------------------------------------------------------------
# the implicit gradient at the optimum


def implicit_newton_step(
    pose: torch.Tensor, status: torch.Tensor, grad: torch.Tensor, hess: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One Newton step at the detached optimum ``pose (B, 4, 4)`` on the autograd graph.

    Args:
        pose: optimum (detached).
        status: ``(B,)`` :class:`PnPStatus`; only OK samples get a gradient.
        grad: ``(B, 6)`` gradient of the cost w.r.t. ``delta`` at ``se3_exp(delta) pose``, delta =
            0, as a differentiable function of the layer's inputs.
        hess: ``(B, 6, 6)`` its exact Hessian (detached).

    Returns:
        ``(se3_exp(step - step.detach()) pose, status)`` with ``step = -H^-1 g`` (value exactly
        ``pose``; gradient the implicit one) and status updated to HESSIAN_DAMPED (Cholesky of
        ``H + 1e-8 mean|diag H| I``) or HESSIAN_NOT_PD (zero gradient) where applicable.
    """
    chol, usable, status = factor_hessian(hess, status)
    grad = torch.where(usable[:, None], grad, torch.zeros_like(grad))
    step = -torch.cholesky_solve(grad[..., None], chol)[..., 0]
    out = se3_exp(step - step.detach()) @ pose
    return out, status


def factor_hessian(
    hess: torch.Tensor, status: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Cholesky factor of ``hess (B, 6, 6)`` with the per-sample fallbacks of the implicit gradient.

    Returns ``(chol (B, 6, 6), usable (B,) bool, status)``: plain Cholesky where ``hess`` is
    positive definite, else of ``H + 1e-8 mean|diag H| I`` (status HESSIAN_DAMPED), else the
    identity with ``usable`` False (status HESSIAN_NOT_PD). Only samples whose status is OK are
    usable.
    """
    hess = 0.5 * (hess + hess.transpose(1, 2))
    ok = status == int(PnPStatus.OK)
    finite = torch.isfinite(hess).flatten(1).all(1)
    hess = torch.where(finite[:, None, None], hess, torch.zeros_like(hess))
    chol, info = torch.linalg.cholesky_ex(hess)
    plain = (info == 0) & finite
    scale = torch.diagonal(hess, dim1=1, dim2=2).abs().mean(1).clamp_min(1e-300)
    eye6 = torch.eye(6, dtype=hess.dtype, device=hess.device)
    chol_d, info_d = torch.linalg.cholesky_ex(hess + 1e-8 * scale[:, None, None] * eye6)
    damped = ~plain & (info_d == 0) & finite
    chol = torch.where(plain[:, None, None], chol, torch.where(damped[:, None, None], chol_d, eye6))
    usable = ok & (plain | damped)
    status = torch.where(
        ok & damped, torch.full_like(status, int(PnPStatus.HESSIAN_DAMPED)), status
    )
    status = torch.where(
        ok & ~plain & ~damped, torch.full_like(status, int(PnPStatus.HESSIAN_NOT_PD)), status
    )
    return chol, usable, status


# --------------------------------------------------------------------------------------------
# input checks shared by the layers


def check_tensors(where: str, **named: object) -> None:
    """InputError unless every named value is a ``torch.Tensor``."""
    for name, t in named.items():
        if not isinstance(t, torch.Tensor):
            raise InputError(where, f"{name} must be a torch.Tensor, got {type(t).__name__}")


def check_finite(where: str, **named: torch.Tensor) -> None:
    """InputError unless every named tensor is finite."""
    for name, t in named.items():
        if not torch.isfinite(t).all():
            raise InputError(where, f"{name} contain NaN or inf")


def check_nonnegative(where: str, weights: torch.Tensor) -> None:
    """InputError if a weight is negative."""
    if (weights < 0).any():
        raise InputError(where, "weights must be non-negative")


def check_intrinsics(intrinsics: torch.Tensor, b: int, where: str) -> torch.Tensor:
    """Validate a pinhole K ``(3, 3)`` or ``(b, 3, 3)``; return it as float64 ``(b, 3, 3)``
    (InputError otherwise)."""
    if not isinstance(intrinsics, torch.Tensor):
        raise InputError(
            where, f"intrinsics must be a torch.Tensor, got {type(intrinsics).__name__}"
        )
    if intrinsics.shape not in ((3, 3), (b, 3, 3)):
        raise InputError(
            where, f"intrinsics must be (3, 3) or ({b}, 3, 3), got {tuple(intrinsics.shape)}"
        )
    if not torch.isfinite(intrinsics).all():
        raise InputError(where, "intrinsics contain NaN or inf")
    k = intrinsics.to(torch.float64).expand(b, 3, 3)
    if not ((k[:, 0, 0] > 0).all() and (k[:, 1, 1] > 0).all()):
        raise InputError(where, "intrinsics must have fx > 0 and fy > 0")
    bottom = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64, device=k.device)
    if (k[:, 2] - bottom).abs().max() > 1e-9 or k[:, 1, 0].abs().max() > 1e-9:
        raise InputError(where, "intrinsics must be upper triangular with last row (0, 0, 1)")
    return k
