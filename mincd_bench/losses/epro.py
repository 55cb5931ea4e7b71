"""EPro-PnP's KL pose loss (Chen et al., CVPR 2022) over our weighted-PnP solver
(``diffpnp.loss: epro``).

The weighted reprojection cost ``c(T) = sum_i w_i |pi(K, T p_i) - u_i|^2`` (pixels^2, scalar
weights ``w_i``: MATR's match scores) defines a pose distribution ``p(T) = exp(-c(T) / 2) / Z``.
The loss is the KL divergence from the Dirac at the GT pose, up to a constant:

    L = c(T_gt) / 2 + log Z,    Z = integral exp(-c(T) / 2) dT,

the first term pulling the GT pose's cost down, the second pushing every other pose's cost up.
``log Z`` is a Monte-Carlo importance-sampling estimate (EPro-PnP's, without its AMIS refinement):
twists ``xi_k ~ q = N(0, Sigma)`` of a left perturbation ``T_k = se3_exp(xi_k) T_hat`` around the
solver's pose ``T_hat``, ``Sigma`` the Laplace approximation ``(H / 2)^-1`` (``H`` the Gauss-Newton
Hessian of ``c`` at ``T_hat``, :func:`~mincd_bench.geometry.reprojection.reprojection_derivatives`),
scaled by ``proposal_scale^2``, and

    log Z ~ logsumexp_k(-c(T_k) / 2 - log q(xi_k)) - log S.

Poses are measured by the twist coordinates (Lebesgue measure on xi; the Jacobian of ``se3_exp``,
1 + O(|xi|^2), is left out). The samples and the proposal carry no gradient; the loss reaches the
weights (and whatever else requires grad in the cost) through ``c(T_gt)`` and every ``c(T_k)``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from mincd_bench.errors import InputError
from mincd_bench.geometry.reprojection import reprojection_cost, reprojection_derivatives
from mincd_bench.geometry.se3 import se3_exp


def epro_kl_loss(
    points: Tensor,
    pixels: Tensor,
    intrinsics: Tensor,
    weights: Tensor,
    center: Tensor,
    gt: Tensor,
    *,
    samples: int = 512,
    generator: torch.Generator | None = None,
    huber: float | None = None,
    proposal_scale: float = 1.0,
) -> Tensor:
    """The KL loss of one sample (module docstring): ``points (N, 3)``, ``pixels (N, 2)``,
    ``intrinsics (3, 3)``, ``weights (N,)`` >= 0, ``center`` the solver's ``(4, 4)`` pose (detached
    here), ``gt (4, 4)``."""
    if samples < 1:
        raise InputError("diffpnp.epro_samples", f"expected >= 1, got {samples}")
    if not proposal_scale > 0:
        raise InputError("diffpnp.epro_proposal_scale", f"expected > 0, got {proposal_scale}")
    dtype = weights.dtype
    p, u, k = points.to(dtype)[None], pixels.to(dtype)[None], intrinsics.to(dtype)
    center = center.detach().to(dtype)
    with torch.no_grad():
        _, hessian = reprojection_derivatives(
            center[None], p, u, k, weights.detach()[None], huber=huber, exact=False
        )
        precision = 0.5 * hessian[0] / proposal_scale**2
        precision = 0.5 * (
            precision + precision.T
        ) + 1e-9 * precision.diagonal().abs().max() * torch.eye(
            6, dtype=dtype, device=weights.device
        )
        chol = torch.linalg.cholesky(precision)  # P = L L^T; xi = L^-T z has covariance P^-1
        z = torch.randn(samples, 6, generator=generator, dtype=dtype, device=weights.device)
        xi = torch.linalg.solve_triangular(chol.T, z.T, upper=True).T
        log_q = (
            -0.5 * (z * z).sum(1) - 3.0 * math.log(2 * math.pi) + torch.log(chol.diagonal()).sum()
        )
        poses = se3_exp(xi) @ center
    costs = reprojection_cost(
        poses,
        p.expand(samples, -1, -1),
        u.expand(samples, -1, -1),
        k,
        weights[None].expand(samples, -1),
        huber=huber,
    )
    log_z = torch.logsumexp(-0.5 * costs - log_q, dim=0) - math.log(samples)
    return (
        0.5 * reprojection_cost(gt.to(dtype)[None], p, u, k, weights[None], huber=huber)[0] + log_z
    )
