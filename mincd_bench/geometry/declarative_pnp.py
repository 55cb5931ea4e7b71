"""Declarative weighted blind-PnP layer (BPnPNet, Campbell et al. 2020) with an implicit backward.

Given a soft correspondence matrix ``W (B, M, N)`` between M pixels (as unit bearings ``b_i``)
and N cloud points ``p_j``, the layer returns ``cloud_to_camera = argmin_T f(W, T)`` with the
weighted angular cost

    f(W, T) = sum_ij w_ij (1 - b_i . N(R p_j + t)),    N(x) = x / |x|.

**Forward.** Start: seeded ``cv2.solvePnPRansac`` (P3P, BPnPNet's settings by default: the
``min(1000, 1.5 M)`` (at least 10) largest entries of W as matches, normalised image coordinates
with threshold 0.01, 1000 iterations); where RANSAC fails, weighted EPnP on the same matches;
then Levenberg-Marquardt (damped Newton with the exact Hessian) on f over all M x N weights.
The cost only needs ``A = W^T B`` (``a_j = sum_i w_ij b_i``): ``f = sum W - sum_j a_j . N(x_j)``,
so an iteration is O(N), not O(M N).

**Backward** (Deep Declarative Networks, Gould et al., Lemma 4.3): ``Dy = -H^-1 D_XY f`` at the
optimum, in left-perturbation coordinates ``T = se3_exp(delta) T*``. Because
``d^2 f / d delta d w_ij = -G_j^T b_i`` with ``G_j = dN(x_j) / d delta``, the vector-Jacobian
product is the outer product ``dL/dw_ij = b_i . (G_j H^-1 dL/ddelta)``: O(M N) time and memory, no
``6 x M N`` Jacobian. As in the official code each ``Dy_ij`` column is clipped to norm
``max_jacobian_norm`` (100) and non-finite entries are zeroed. Gradients flow to W only (pixels,
points and K are treated as constants, as in BPnPNet).

LM, fallbacks and flags are those of :mod:`mincd_bench.geometry.lm` (``lm_on_se3``, ``PnPResult`` /
``PnPStatus``).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from mincd_bench.errors import InputError
from mincd_bench.geometry.epnp import weighted_epnp
from mincd_bench.geometry.lm import (
    PnPResult,
    PnPStatus,
    check_finite,
    check_intrinsics,
    check_nonnegative,
    check_tensors,
    factor_hessian,
    lm_on_se3,
)
from mincd_bench.geometry.se3 import hat, rotvec_translation_to_transform, se3_exp

_WHERE = "geometry.declarative_pnp.declarative_pnp"


def pixels_to_bearings(pixels: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Pixels ``(B, M, 2)`` and K ``(3, 3)`` / ``(B, 3, 3)`` -> unit bearing vectors
    ``(B, M, 3)``."""
    ones = torch.ones_like(pixels[..., :1])
    k_inv = torch.linalg.inv(intrinsics.expand(pixels.shape[0], 3, 3))
    rays = torch.cat([pixels, ones], dim=-1) @ k_inv.transpose(1, 2)
    return torch.nn.functional.normalize(rays, dim=-1)


def angular_cost(
    cloud_to_camera: torch.Tensor,
    weights: torch.Tensor,
    bearings: torch.Tensor,
    points: torch.Tensor,
) -> torch.Tensor:
    """``f(W, T) = sum_ij w_ij (1 - b_i . N(R p_j + t))`` of shape ``(B,)``, O(M N) directly
    (reference)."""
    x = points @ cloud_to_camera[:, :3, :3].transpose(1, 2) + cloud_to_camera[:, None, :3, 3]
    cos = bearings @ torch.nn.functional.normalize(x, dim=-1).transpose(1, 2)
    return (weights * (1 - cos)).sum((1, 2))


class DeclarativePnPFunction(torch.autograd.Function):
    """``(weights, bearings, points, start, options) -> (pose, cost, iterations, status)``, float64.

    Only ``pose`` is differentiable, and only w.r.t. ``weights``.
    """

    @staticmethod
    def forward(
        ctx, weights, bearings, points, start, active, max_iterations, xtol, max_jacobian_norm
    ):
        problem = AngularProblem(weights, bearings, points)
        pose, cost, iters, status = lm_on_se3(
            start,
            problem.cost,
            problem.derivatives,
            depth_scale=problem.depth_scale(start),
            max_iterations=max_iterations,
            xtol=xtol,
            active=active,
            cost_magnitude_fn=lambda c: problem.wsum,
        )
        status = torch.where(active, status, torch.full_like(status, int(PnPStatus.DEGENERATE)))
        _, hess = problem.derivatives(pose)
        chol, usable, status = factor_hessian(hess, status)
        ctx.save_for_backward(bearings, points, pose, chol, usable)
        ctx.max_jacobian_norm = max_jacobian_norm
        ctx.mark_non_differentiable(cost, iters, status)
        return pose, cost, iters, status

    @staticmethod
    def backward(ctx, grad_pose, _cost, _iters, _status):
        bearings, points, pose, chol, usable = ctx.saved_tensors
        if grad_pose is None or not ctx.needs_input_grad[0]:
            return (None,) * 8
        # dL / d delta through T = se3_exp(delta) T*, at delta = 0
        with torch.enable_grad():
            delta = torch.zeros(
                pose.shape[0], 6, dtype=pose.dtype, device=pose.device, requires_grad=True
            )
            (grad_delta,) = torch.autograd.grad(se3_exp(delta) @ pose, delta, grad_pose)
        grad_delta = torch.where(usable[:, None], grad_delta, torch.zeros_like(grad_delta))
        u = torch.cholesky_solve(grad_delta[..., None], chol)[..., 0]  # H^-1 dL/ddelta
        x, n, r = _camera_points(pose, points.transpose(1, 2))
        g_u = (
            _tangent(torch.linalg.cross(u[:, :3, None].expand_as(x), x, dim=1) + u[:, 3:, None], n)
            / r[:, None]
        )  # G_j u (B, 3, N)
        grad_w = bearings @ g_u  # (B, M, N)
        if ctx.max_jacobian_norm is not None:
            # |Dy_ij| = |H^-1 G_j^T b_i|: Q_j = G_j H^-2 G_j^T, norm^2 = b_i^T Q_j b_i
            gx = _g_matrices(x, n, r)  # (B, N, 3, 6)
            hinv = torch.cholesky_inverse(chol)
            gh = gx @ hinv[:, None]
            q = gh @ gh.transpose(-1, -2)
            norm = torch.einsum("bmi,bnij,bmj->bmn", bearings, q, bearings).clamp_min(0).sqrt()
            grad_w = grad_w * (ctx.max_jacobian_norm / (norm + 1e-6)).clamp_max(1.0)
        grad_w = torch.nan_to_num(grad_w, nan=0.0, posinf=0.0, neginf=0.0)
        return grad_w, None, None, None, None, None, None, None


def declarative_pnp(
    weights: torch.Tensor,
    pixels: torch.Tensor,
    points: torch.Tensor,
    intrinsics: torch.Tensor,
    *,
    start: torch.Tensor | None = None,
    topk: int | None = None,
    ransac_threshold: float = 0.01,
    ransac_iterations: int = 1000,
    ransac_confidence: float = 0.99,
    seed: int = 0,
    max_iterations: int = 100,
    xtol: float = 1e-10,
    max_jacobian_norm: float | None = 100.0,
) -> PnPResult:
    """Declarative blind-PnP layer.

    Args:
        weights: ``(B, M, N)`` non-negative soft matches (e.g. a Sinkhorn plan) of pixel i to point
            j.
        pixels: ``(B, M, 2)`` pixels ``(u, v)``.
        points: ``(B, N, 3)`` cloud-frame points.
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)``.
        start: optional ``(B, 4, 4)`` start pose (skips RANSAC).
        topk: matches given to RANSAC (default BPnPNet's ``min(1000, round(1.5 M))``, at least 10).
        ransac_threshold: RANSAC inlier threshold in normalised image coordinates (BPnPNet: 0.01).
        ransac_iterations, ransac_confidence: ``cv2.solvePnPRansac`` settings (P3P).
        seed: ``cv2.setRNGSeed`` before each sample's RANSAC (deterministic starts).
        max_iterations, xtol: LM settings (see :func:`mincd_bench.geometry.lm.lm_on_se3`).
        max_jacobian_norm: clip of each ``Dy_ij`` column in the backward (official code: 100;
            None disables it).

    Returns:
        :class:`~mincd_bench.geometry.lm.PnPResult` (caller's dtype); ``cloud_to_camera`` is
        differentiable w.r.t. ``weights``. Samples with fewer than 4 positive weights get status
        TOO_FEW_POINTS; samples without any start (RANSAC and EPnP failed) DEGENERATE; both return
        the identity with zero gradient.
    """
    w64, u64, p64, k64, dtype = _validate(weights, pixels, points, intrinsics)
    b, m, n = w64.shape
    if start is not None and (tuple(start.shape) != (b, 4, 4) or not torch.isfinite(start).all()):
        raise InputError(_WHERE, f"start must be a finite ({b}, 4, 4) tensor")
    bearings = pixels_to_bearings(u64, k64)
    with torch.no_grad():
        few = (w64 > 0).flatten(1).sum(1) < 4
        if start is None:
            start, found = _ransac_starts(
                w64,
                bearings,
                p64,
                u64,
                k64,
                topk,
                ransac_threshold,
                ransac_iterations,
                ransac_confidence,
                seed,
                ~few,
            )
        else:
            start, found = (
                start.detach().to(torch.float64),
                torch.ones(b, dtype=torch.bool, device=w64.device),
            )
        active = found & ~few
        eye = torch.eye(4, dtype=torch.float64, device=w64.device).expand(b, 4, 4)
        start = torch.where(active[:, None, None], start, eye)
    pose, cost, iters, status = DeclarativePnPFunction.apply(
        w64, bearings.detach(), p64.detach(), start, active, max_iterations, xtol, max_jacobian_norm
    )
    status = torch.where(few, torch.full_like(status, int(PnPStatus.TOO_FEW_POINTS)), status)
    cost = torch.where(active, cost, torch.full_like(cost, float("inf")))
    converged = status <= int(PnPStatus.HESSIAN_NOT_PD)
    return PnPResult(pose.to(dtype), converged, cost.to(dtype), iters, status)


# --------------------------------------------------------------------------------------------
# the angular cost


class AngularProblem:
    """The angular cost through ``A = W^T B``: ``f = sum W - sum_j a_j . N(x_j)``;
    :meth:`derivatives` gives its gradient ``(B, 6)`` and exact Hessian ``(B, 6, 6)`` w.r.t.
    ``delta`` of ``se3_exp(delta) T`` at 0 (closed form, differentiable in ``weights``)."""

    def __init__(self, weights, bearings, points):
        self.a = bearings.transpose(1, 2) @ weights  # (B, 3, N)
        self.wsum = weights.sum((1, 2))
        self.wcol = weights.sum(1)  # (B, N)
        self.pt = points.transpose(1, 2)  # (B, 3, N)

    def depth_scale(self, pose):
        _, _, r = _camera_points(pose, self.pt)
        return (self.wcol * r).sum(1) / self.wcol.sum(1).clamp_min(1e-300)

    def cost(self, pose):
        _, n, _ = _camera_points(pose, self.pt)
        return self.wsum - (self.a * n).sum((1, 2))

    def derivatives(self, pose):
        x, n, r = _camera_points(pose, self.pt)
        a = self.a
        an = (a * n).sum(1)  # (B, N)
        ir2 = 1 / (r * r)
        e = -(a - an[:, None] * n) / r[:, None]  # d f_j / d x_j, (B, 3, N)
        grad = torch.cat([torch.linalg.cross(x, e, dim=1), e], dim=1).sum(-1)
        # J_X^T S J_X with S = (a n^T + n a^T + an (I - 3 n n^T)) / r^2 and J_X = [-hat(x), I]
        l_a = torch.cat([torch.linalg.cross(x, a, dim=1), a], dim=1)  # J_X^T a, (B, 6, N)
        l_n = torch.cat([torch.zeros_like(n), n], dim=1)  # J_X^T n (x x n = 0)
        t1 = (l_a * ir2[:, None]) @ l_n.transpose(1, 2)
        c = an * ir2
        eye3 = torch.eye(3, dtype=x.dtype, device=x.device)
        xc = x * c[:, None]
        ww = ((xc * x).sum((1, 2)))[:, None, None] * eye3 - xc @ x.transpose(1, 2)
        wv = hat(xc.sum(-1))
        vv = c.sum(-1)[:, None, None] * eye3 - 3 * (n * c[:, None]) @ n.transpose(1, 2)
        # second-order terms of the chart x(delta) = x + w x x + v + (w x (w x x) + w x v) / 2
        big_e = e @ x.transpose(1, 2)
        ww = (
            ww
            + 0.5 * (big_e + big_e.transpose(1, 2))
            - torch.diagonal(big_e, dim1=1, dim2=2).sum(-1)[:, None, None] * eye3
        )
        wv = wv - 0.5 * hat(e.sum(-1))
        hess = torch.cat(
            [torch.cat([ww, wv], dim=2), torch.cat([wv.transpose(1, 2), vv], dim=2)], dim=1
        )
        hess = hess + t1 + t1.transpose(1, 2)
        return grad, 0.5 * (hess + hess.transpose(1, 2))


def _camera_points(pose, pt):
    x = pose[:, :3, :3] @ pt + pose[:, :3, 3:]
    r = x.norm(dim=1).clamp_min(1e-300)
    return x, x / r[:, None], r


def _tangent(v, n):
    """``(I - n n^T) v`` for ``(B, 3, N)`` arrays."""
    return v - (v * n).sum(1, keepdim=True) * n


def _g_matrices(x, n, r):
    """``G_j = (I - n n^T) / r [-hat(x_j), I]`` as ``(B, N, 3, 6)``."""
    xt, nt = x.transpose(1, 2), n.transpose(1, 2)
    proj = (torch.eye(3, dtype=x.dtype, device=x.device) - nt[..., :, None] * nt[..., None, :]) / r[
        ..., None, None
    ]
    jx = torch.cat(
        [-hat(xt), torch.eye(3, dtype=x.dtype, device=x.device).expand(*xt.shape[:-1], 3, 3)],
        dim=-1,
    )
    return proj @ jx


def _ransac_starts(
    w, bearings, points, pixels, k, topk, threshold, iterations, confidence, seed, todo
):
    """Per-sample start ``(B, 4, 4)`` from seeded P3P-RANSAC on the top-k entries of W; EPnP
    fallback."""
    b, m, n = w.shape
    k_top = topk if topk is not None else min(1000, round(1.5 * m))
    k_top = max(min(max(k_top, 10), m * n), 4)
    vals, flat = torch.topk(w.flatten(1), k_top, dim=1)
    rows, cols = flat // n, flat % n
    starts = torch.eye(4, dtype=torch.float64, device=w.device).repeat(b, 1, 1)
    found = torch.zeros(b, dtype=torch.bool, device=w.device)
    idx = torch.arange(b, device=w.device)[:, None]
    sel_b = bearings[idx, rows]  # (B, k, 3)
    sel_p = points[idx, cols]  # (B, k, 3)
    sel_u = pixels[idx, rows]
    eye = np.eye(3)
    for i in range(b):
        if not todo[i]:
            continue
        keep = vals[i] > 0
        if int(keep.sum()) < 4:
            continue
        obj = sel_p[i][keep].cpu().numpy()
        img = (sel_b[i][keep, :2] / sel_b[i][keep, 2:]).cpu().numpy()
        cv2.setRNGSeed(seed)
        ok, rvec, tvec, _ = cv2.solvePnPRansac(
            obj,
            img,
            eye,
            None,
            iterationsCount=iterations,
            reprojectionError=threshold,
            confidence=confidence,
            flags=cv2.SOLVEPNP_P3P,
        )
        if ok and rvec is not None and np.isfinite(rvec).all() and np.isfinite(tvec).all():
            params = torch.as_tensor(
                np.concatenate([rvec[:, 0], tvec[:, 0]]), dtype=torch.float64, device=w.device
            )
            starts[i] = rotvec_translation_to_transform(params)
            found[i] = True
    missing = todo & ~found
    if missing.any():
        sel_w = torch.where(vals > 0, vals, torch.zeros_like(vals))
        pose, ok = weighted_epnp(sel_p[missing], sel_u[missing], k[missing], sel_w[missing])
        starts[missing] = torch.where(ok[:, None, None], pose, starts[missing])
        found[missing] = ok
    return starts, found


def _validate(weights, pixels, points, intrinsics):
    check_tensors(_WHERE, weights=weights, pixels=pixels, points=points)
    if weights.ndim != 3:
        raise InputError(_WHERE, f"weights must be (B, M, N), got shape {tuple(weights.shape)}")
    b, m, n = weights.shape
    if tuple(pixels.shape) != (b, m, 2):
        raise InputError(
            _WHERE, f"pixels must be ({b}, {m}, 2) to match weights, got {tuple(pixels.shape)}"
        )
    if tuple(points.shape) != (b, n, 3):
        raise InputError(
            _WHERE, f"points must be ({b}, {n}, 3) to match weights, got {tuple(points.shape)}"
        )
    if m < 4 or n < 4:
        raise InputError(_WHERE, f"need at least 4 pixels and 4 points, got M = {m}, N = {n}")
    check_finite(_WHERE, weights=weights, pixels=pixels, points=points)
    check_nonnegative(_WHERE, weights)
    k = check_intrinsics(intrinsics, b, _WHERE)
    return (
        weights.to(torch.float64),
        pixels.to(torch.float64),
        points.to(torch.float64),
        k,
        weights.dtype,
    )
