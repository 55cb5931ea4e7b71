"""The weighted (robust) reprojection cost of a pinhole camera, its closed-form derivatives on
SE(3), and LM on it.

For ``cloud_to_camera`` T (``x_cam = R x + t``), points ``p_i``, pixels ``u_i`` and weights ``w_i``

    cost(T) = sum_i w_i rho(|pi(K, T p_i) - u_i|^2)        (pixels^2)

with ``rho(s) = s`` or, with ``huber = k`` (pixels), ``rho(s) = s`` for ``s <= k^2`` and
``2 k sqrt(s) - k^2`` above. Gradient and Hessian are taken w.r.t. a left perturbation
``se3_exp(delta) T`` at ``delta = 0``, in closed form (no autograd, but differentiable in every
input): the exact Hessian (residual curvature and the chart's second-order terms included), or the
robust Gauss-Newton one ``2 sum w J^T (rho' I + 2 rho'' r r^T) J`` used by the LM steps. Points
behind the camera are projected through the centre like any other (mirrored, as OpenCV's
projection does); depths with ``|z| < min_depth`` are clamped to ``+-min_depth`` (no depth
derivative there). Used by the +Diff. PnP layer (:func:`mincd_bench.geometry.epnp.solve_pnp`) and
EPro-PnP's KL loss (:mod:`mincd_bench.losses.epro`).
"""

from __future__ import annotations

from functools import cached_property

import torch

from mincd_bench.geometry.lm import lm_on_se3
from mincd_bench.geometry.se3 import hat


def reprojection_residuals(
    cloud_to_camera: torch.Tensor,
    points: torch.Tensor,
    pixels: torch.Tensor,
    intrinsics: torch.Tensor,
    *,
    min_depth: float = 1e-4,
) -> torch.Tensor:
    """``pi(K, T p) - u`` of shape ``(B, N, 2)`` (pixels), ``|depth|`` clamped at ``min_depth``."""
    prob = ReprojectionProblem(
        points,
        pixels,
        intrinsics.expand(points.shape[0], 3, 3),
        torch.ones_like(points[..., 0]),
        None,
        min_depth,
    )
    proj = prob.project(cloud_to_camera)
    return torch.stack([proj.r_u, proj.r_v], dim=-1)


def reprojection_cost(
    cloud_to_camera: torch.Tensor,
    points: torch.Tensor,
    pixels: torch.Tensor,
    intrinsics: torch.Tensor,
    weights: torch.Tensor,
    *,
    huber: float | None = None,
    min_depth: float = 1e-4,
) -> torch.Tensor:
    """``sum_i w_i rho(|r_i|^2)`` of shape ``(B,)`` (pixels^2); differentiable in every argument."""
    return ReprojectionProblem(
        points, pixels, intrinsics.expand(points.shape[0], 3, 3), weights, huber, min_depth
    ).cost(cloud_to_camera)


def reprojection_derivatives(
    cloud_to_camera: torch.Tensor,
    points: torch.Tensor,
    pixels: torch.Tensor,
    intrinsics: torch.Tensor,
    weights: torch.Tensor,
    *,
    huber: float | None = None,
    min_depth: float = 1e-4,
    exact: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Gradient ``(B, 6)`` and Hessian ``(B, 6, 6)`` of :func:`reprojection_cost` w.r.t. a left
    perturbation ``se3_exp(delta) T`` at ``delta = 0``; ``exact=False`` gives the robust
    Gauss-Newton Hessian ``2 sum w J^T (rho' I + 2 rho'' r r^T) J`` used by the LM steps. Closed
    form (no autograd), differentiable."""
    prob = ReprojectionProblem(
        points, pixels, intrinsics.expand(points.shape[0], 3, 3), weights, huber, min_depth
    )
    return prob.derivatives(cloud_to_camera, exact=exact)


def levenberg_marquardt(
    pose: torch.Tensor,
    points: torch.Tensor,
    pixels: torch.Tensor,
    intrinsics: torch.Tensor,
    weights: torch.Tensor,
    *,
    huber: float | None = None,
    max_iterations: int = 50,
    xtol: float = 1e-10,
    min_depth: float = 1e-4,
    active: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Batched LM on :func:`reprojection_cost` from ``pose (B, 4, 4)`` (float64, no gradient).

    :func:`mincd_bench.geometry.lm.lm_on_se3` with the robust Gauss-Newton Hessian
    ``H = 2 sum w J^T (rho' I + 2 rho'' r r^T) J`` and ``g = 2 sum w rho' J^T r``; the translation
    step is made relative by the weighted mean distance of the points from the camera.

    Returns:
        ``(pose (B, 4, 4), cost (B,), iterations (B,) int64, status (B,) int64)``, as ``lm_on_se3``.
    """
    with torch.no_grad():
        prob = ReprojectionProblem(
            points, pixels, intrinsics.expand(points.shape[0], 3, 3), weights, huber, min_depth
        )
        return prob.refine(pose, max_iterations, xtol, active)


# --------------------------------------------------------------------------------------------
# the problem


def _transform_points(rows, pt_h):
    """``rows (B, ..., 3, 4) @ pt_h (B, [1,] 4, N)`` as one batched matmul per sample, every
    candidate's rows stacked (``(B, 3C, 4) @ (B, 4, N)``): no broadcast copy of the points, no
    separate translation add."""
    b, n = rows.shape[0], pt_h.shape[-1]
    return (rows.reshape(b, -1, 4) @ pt_h.reshape(b, 4, n)).reshape(*rows.shape[:-1], n)


def _inverse_depth(z, min_depth):
    """``(1 / z_eff, free)``: ``|z| <= min_depth`` clamped to ``+-min_depth`` (``+`` for ``z = 0``),
    ``free`` where it is not clamped."""
    free = z.abs() > min_depth
    clamped = torch.full_like(z, min_depth).masked_fill_(z < 0, -min_depth)
    return 1 / torch.where(free, z, clamped), free


class _Projection:
    """Camera-frame points ``x (..., 3, N)`` and residuals ``r_u``, ``r_v`` ``(..., N)`` of a
    pose."""

    def __init__(self, pose, prob):
        x = _transform_points(pose[..., :3, :], prob.pt_h)
        self.x = x
        self.iz, self.free = _inverse_depth(x[..., 2, :], prob.min_depth)
        self.q1 = x[..., 0, :] * self.iz
        self.q2 = x[..., 1, :] * self.iz
        k = prob.k
        self.fx, self.s, self.cx = k[..., 0, 0, None], k[..., 0, 1, None], k[..., 0, 2, None]
        self.fy, self.cy = k[..., 1, 1, None], k[..., 1, 2, None]
        self.r_u = self.fx * self.q1 + self.s * self.q2 + self.cx - prob.u
        self.r_v = self.fy * self.q2 + self.cy - prob.v


class ReprojectionProblem:
    """A weighted reprojection problem: ``points (B, N, 3)``, ``pixels (B, N, 2)``, ``k (B, 3, 3)``,
    ``w (B, N)``, ``huber`` (px or None), ``min_depth``; kept as ``pt_h (B, 4, N)`` (homogeneous
    points), ``u``, ``v`` ``(B, N)``."""

    def __init__(self, points, pixels, k, w, huber, min_depth):
        self.points, self.pixels = points, pixels
        pt = points.transpose(-1, -2)
        self.pt_h = torch.cat([pt, torch.ones_like(pt[..., :1, :])], -2)  # (B, 4, N): [p; 1]
        self.u, self.v = pixels[..., 0], pixels[..., 1]
        self.k, self.w, self.huber, self.min_depth = k, w, huber, min_depth

    def with_weights(self, w):
        return ReprojectionProblem(self.points, self.pixels, self.k, w, self.huber, self.min_depth)

    def broadcast(self):
        """The same problem with a singleton candidate dim: poses ``(B, C, 4, 4)`` give costs
        ``(B, C)``."""
        return ReprojectionProblem(
            self.points[:, None],
            self.pixels[:, None],
            self.k[:, None],
            self.w[:, None],
            self.huber,
            self.min_depth,
        )

    def project(self, pose):
        return _Projection(pose, self)

    @cached_property
    def _centred(self):
        """``K0`` (the intrinsics without the principal point) and ``c - u``, ``c - v`` ``(B, N)``:
        what :meth:`residuals` adds after the division."""
        k0 = self.k.clone()
        k0[..., :2, 2] = 0
        return k0, self.k[..., 0, 2, None] - self.u, self.k[..., 1, 2, None] - self.v

    def residuals(self, pose):
        """``(r_u, r_v)`` of ``pose`` as :class:`_Projection` has them, in fewer ops (what a cost
        needs): ``[K0 R, K0 t] [p; 1]`` in one matmul (``fx x + s y``, ``fy y``, ``z``), then
        ``/ z + (c - u)``."""
        k0, offset_u, offset_v = self._centred
        m = _transform_points(k0 @ pose[..., :3, :], self.pt_h)
        iz, _ = _inverse_depth(m[..., 2, :], self.min_depth)
        return m[..., 0, :] * iz + offset_u, m[..., 1, :] * iz + offset_v

    def cost(self, pose):
        r_u, r_v = self.residuals(pose)
        return (self.w * _huber_rho(r_u**2 + r_v**2, self.huber)).sum(-1)

    def irls_weights(self, pose):
        """``w_i rho'(|r_i|^2)`` at ``pose``: the weights of an IRLS re-solve (``w`` without
        Huber)."""
        r_u, r_v = self.residuals(pose)
        return self.w * _huber_weight(r_u**2 + r_v**2, self.huber)

    def derivatives(self, pose, exact=True, with_hessian=True):
        """Closed-form gradient ``(B, 6)`` / Hessian ``(B, 6, 6)`` of :meth:`cost` w.r.t. ``delta``
        of ``se3_exp(delta) pose`` at 0; ``exact=False``: the robust Gauss-Newton Hessian of the LM
        steps; ``with_hessian=False``: ``(gradient, None)``."""
        pj = self.project(pose)
        x, iz, free = pj.x, pj.iz, pj.free.to(pose.dtype)
        x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
        # d pi / d X of both residual rows, per component (B, N): a_u = fx dq1 + s dq2, a_v = fy dq2
        # with dq1 = (iz, 0, -q1 iz free), dq2 = (0, iz, -q2 iz free)
        fx, s, fy = pj.fx, pj.s, pj.fy
        au0, au1 = fx * iz, s * iz
        au2 = -(fx * pj.q1 + s * pj.q2) * iz * free
        av1 = fy * iz
        av2 = -fy * pj.q2 * iz * free
        # J^T rows (B, 6, N): (X x a, a), X x a written out (a_v has no first component)
        j_u = torch.stack(
            [x1 * au2 - x2 * au1, x2 * au0 - x0 * au2, x0 * au1 - x1 * au0, au0, au1, au2], dim=1
        )
        zero = torch.zeros_like(iz)
        j_v = torch.stack([x1 * av2 - x2 * av1, -x0 * av2, x0 * av1, zero, av1, av2], dim=1)
        a_u, a_v = j_u[:, 3:], j_v[:, 3:]
        s2 = pj.r_u**2 + pj.r_v**2
        c = 2 * self.w * _huber_weight(s2, self.huber)  # (B, N)
        cr_u, cr_v = c * pj.r_u, c * pj.r_v
        grad = (j_u @ cr_u[..., None] + j_v @ cr_v[..., None])[..., 0]
        if not with_hessian:
            return grad, None
        hess = (j_u * c[:, None]) @ j_u.transpose(1, 2) + (j_v * c[:, None]) @ j_v.transpose(1, 2)
        if self.huber is not None:
            # rho'' term 4 w rho''(s) (J^T r)(J^T r)^T (linear branch only): with it the
            # Gauss-Newton Hessian has the true (zero) radial curvature of an outlier, so IRLS
            # converges fast
            outer = s2 > self.huber**2
            s_safe = torch.where(outer, s2, torch.ones_like(s2))
            rho2 = torch.where(
                outer, -self.huber / (2 * s_safe * s_safe.sqrt()), torch.zeros_like(s2)
            )
            q = j_u * pj.r_u[:, None] + j_v * pj.r_v[:, None]
            hess = hess + (q * (4 * self.w * rho2)[:, None]) @ q.transpose(1, 2)
        if not exact:
            return grad, hess
        # residual curvature: sum_k c r_k (J_X^T grad^2 pi_k J_X) with grad^2 pi_k = alpha H(q1) +
        # beta H(q2)
        alpha = c * pj.r_u * pj.fx
        beta = c * (pj.r_u * pj.s + pj.r_v * pj.fy)
        iz2 = iz * iz * free
        m0, m1 = alpha * iz2, beta * iz2  # m = (m0, m1, 0)
        gamma = 2 * (alpha * pj.q1 + beta * pj.q2) * iz2
        one = torch.ones_like(iz)
        l3 = torch.stack([x1, -x0, zero, zero, zero, one], dim=1)  # J_X^T e3 = (X x e3, e3)
        lm = torch.stack([-x2 * m1, x2 * m0, x0 * m1 - x1 * m0, m0, m1, zero], dim=1)  # J_X^T m
        cross = lm @ l3.transpose(1, 2)
        hess = hess - cross - cross.transpose(1, 2) + (l3 * gamma[:, None]) @ l3.transpose(1, 2)
        # second-order terms of the chart X(delta) = X + w x X + v + (w x (w x X) + w x v) / 2
        e = a_u * cr_u[:, None] + a_v * cr_v[:, None]  # (B, 3, N): d cost / d X
        big_e = e @ x.transpose(1, 2)  # sum_i e_i X_i^T
        eye3 = torch.eye(3, dtype=pose.dtype, device=pose.device)
        e_sum = e.sum(-1)
        ww = (
            0.5 * (big_e + big_e.transpose(1, 2))
            - torch.diagonal(big_e, dim1=1, dim2=2).sum(-1)[:, None, None] * eye3
        )
        wv = -0.5 * hat(e_sum)
        chart = torch.cat(
            [
                torch.cat([ww, wv], dim=2),
                torch.cat([wv.transpose(1, 2), torch.zeros_like(ww)], dim=2),
            ],
            dim=1,
        )
        return grad, hess + chart

    def refine(self, pose, max_iterations, xtol, active):
        """LM from ``pose (B, 4, 4)``: see :func:`levenberg_marquardt` (no gradient)."""
        x0 = self.project(pose).x
        distance = (x0 * x0).sum(1).sqrt()  # |X| per point (norm over dim 1 is slower here)
        depth_scale = (self.w * distance).sum(1) / self.w.sum(1).clamp_min(1e-300)
        return lm_on_se3(
            pose,
            self.cost,
            lambda t: self.derivatives(t, exact=False),
            depth_scale=depth_scale,
            max_iterations=max_iterations,
            xtol=xtol,
            active=active,
        )


def _huber_rho(r2, huber):
    if huber is None:
        return r2
    r = torch.where(r2 > huber**2, r2, torch.ones_like(r2)).sqrt()
    return torch.where(r2 <= huber**2, r2, 2 * huber * r - huber**2)


def _huber_weight(r2, huber):
    """``rho'(s)`` at ``s = r2``."""
    if huber is None:
        return torch.ones_like(r2)
    r = torch.where(r2 > huber**2, r2, torch.ones_like(r2)).sqrt()
    return torch.where(r2 <= huber**2, torch.ones_like(r2), huber / r)
