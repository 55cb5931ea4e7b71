"""The +Diff. PnP layer: weighted EPnP, then Levenberg-Marquardt, with an implicit-function
gradient.

``solve_pnp(points (B, N, 3), pixels (B, N, 2), K, weights (B, N)) -> PnPResult`` estimates
``cloud_to_camera`` (``x_cam = R x + t``) minimising the weighted reprojection error

    cost(T) = sum_i w_i rho(|pi(K, T p_i) - u_i|^2)        (pixels^2)

with ``rho(s) = s`` or, with ``huber = k`` (pixels), ``rho(s) = s`` for ``s <= k^2`` and
``2 k sqrt(s) - k^2`` above (the cost, its closed-form derivatives and LM on it:
:mod:`mincd_bench.geometry.reprojection`; the LM core, the implicit step and the result type shared
with the declarative layer: :mod:`mincd_bench.geometry.lm`). Steps:

1. **Weighted EPnP** (Lepetit et al. 2009), :func:`weighted_epnp`: control points at the weighted
   centroid and along the weighted principal axes; rows of M scaled by ``sqrt(w_i)``; kernel of
   ``M^T M`` (12 x 12, or 9 x 9 with three control points for the planar case); betas from
   Lepetit's three linearised subsets (never the minimum-norm 6 x 10 solve), each refined by
   Gauss-Newton on the control-point distances; sign fixed so the weighted depth is positive;
   pose by weighted absolute orientation (Kabsch / Umeyama without scale). All candidates
   (3 general + 2 planar, plus up to 8 from P3P on the highest-weight points when a sample has
   at most 16 positive weights, which makes N = 4 exact) are scored by the cost and the best
   one is kept per sample.
2. **Levenberg-Marquardt** on ``cost`` (robust Gauss-Newton normal equations
   ``2 sum w J^T (rho' I + 2 rho'' r r^T) J``, Marquardt diagonal damping) with per-sample
   acceptance, left perturbations ``T <- se3_exp(delta) T``. With ``huber`` the EPnP start is
   first re-solved with IRLS weights (``robust_init_iterations``).
3. **Gradient**: at the detached optimum ``T*`` one Newton step ``delta = -H^-1 g`` is taken on the
   autograd graph (``g`` = gradient of the cost w.r.t. ``delta`` at 0, a function of points,
   pixels, K and weights; ``H`` its exact Hessian, detached). By the implicit function theorem
   ``d delta / d inputs`` is the exact derivative of the optimum. The returned pose is
   ``se3_exp(delta - delta.detach()) T*``: its value is exactly ``T*`` and its gradient is the
   implicit one. If ``H`` is not positive definite a damped Cholesky (``H + 1e-8 mean(diag H) I``)
   is tried; if that fails too, or the sample did not converge, its gradient is zero.

Points behind the camera are projected through the centre like any other (mirrored, as
OpenCV's projection does), so under a robust kernel they act as bounded outliers; depths with
``|z| < min_depth`` are clamped to ``+-min_depth`` (no depth derivative there). Per-sample
failures never give a NaN pose: see :class:`~mincd_bench.geometry.lm.PnPStatus`. Solvers run in
float64; the result has the caller's dtype and device.
"""

from __future__ import annotations

import torch

from mincd_bench.errors import InputError
from mincd_bench.geometry.lm import (
    PnPResult,
    PnPStatus,
    check_finite,
    check_intrinsics,
    check_nonnegative,
    check_tensors,
    implicit_newton_step,
)
from mincd_bench.geometry.reprojection import ReprojectionProblem

_WHERE = "geometry.epnp.solve_pnp"
# P3P start candidates are added when some sample has at most this many positive weights
_P3P_MAX_POINTS = 16


# --------------------------------------------------------------------------------------------
# public entry points


def solve_pnp(
    points: torch.Tensor,
    pixels: torch.Tensor,
    intrinsics: torch.Tensor,
    weights: torch.Tensor | None = None,
    *,
    huber: float | None = None,
    init: torch.Tensor | None = None,
    max_iterations: int = 50,
    xtol: float = 1e-10,
    min_depth: float = 1e-4,
    robust_init_iterations: int = 3,
) -> PnPResult:
    """Differentiable weighted PnP: weighted EPnP start, LM refinement, implicit gradient.

    Args:
        points: ``(B, N, 3)`` cloud-frame points (metres), N >= 4.
        pixels: ``(B, N, 2)`` matched pixels ``(u, v)``.
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)`` pinhole K (fx, fy > 0, last row 0 0 1; skew
            allowed).
        weights: ``(B, N)`` non-negative confidences (default all ones); zero = ignored.
        huber: Huber threshold in pixels (None: plain least squares).
        init: optional ``(B, 4, 4)`` start pose replacing the EPnP start.
        max_iterations: LM iteration cap (a sample that hits it gets status MAX_ITERATIONS).
        xtol: convergence when a lightly damped (lambda < 1) step has
            ``|omega| + |v| / mean depth < xtol`` (radians + relative translation).
        min_depth: ``|depth|`` (points' units) below which the depth is clamped in the projection.
        robust_init_iterations: with ``huber``, EPnP is re-solved this many times with IRLS
            weights ``w_i min(1, k / |r_i|)`` and the best-scoring start is kept.

    Returns:
        :class:`PnPResult`; ``cloud_to_camera`` carries gradients to points, pixels, intrinsics
        and weights (whichever require grad) when grad mode is on.
    """
    p, u, k, w, dtype = _validate(points, pixels, intrinsics, weights, _WHERE)
    if max_iterations < 0:
        raise InputError(_WHERE, f"max_iterations must be >= 0, got {max_iterations}")
    if huber is not None and not huber > 0:
        raise InputError(_WHERE, f"huber must be > 0 or None, got {huber}")
    if init is not None and (
        tuple(init.shape) != (p.shape[0], 4, 4) or not torch.isfinite(init).all()
    ):
        raise InputError(_WHERE, f"init must be a finite ({p.shape[0]}, 4, 4) tensor")
    b = p.shape[0]
    with torch.no_grad():
        prob = ReprojectionProblem(p.detach(), u.detach(), k.detach(), w.detach(), huber, min_depth)
        status = torch.full((b,), int(PnPStatus.OK), dtype=torch.long, device=p.device)
        few = (prob.w > 0).sum(1) < 4
        status[few] = int(PnPStatus.TOO_FEW_POINTS)
        if init is None:
            safe = (
                prob
                if not few.any()
                else prob.with_weights(torch.where(few[:, None], torch.ones_like(prob.w), prob.w))
            )
            pose0, _, found = _epnp_robust(safe, robust_init_iterations if huber else 0)
            status[~found & ~few] = int(PnPStatus.DEGENERATE)
        else:
            pose0 = init.detach().to(torch.float64)
        failed = status != int(PnPStatus.OK)
        eye = torch.eye(4, dtype=torch.float64, device=p.device).expand(b, 4, 4)
        pose0 = torch.where(failed[:, None, None], eye, pose0)
        pose, cost, iters, lm_status = prob.refine(pose0, max_iterations, xtol, ~failed)
        status = torch.where(failed, status, lm_status)
        cost = torch.where(failed, torch.full_like(cost, float("inf")), cost)

    if torch.is_grad_enabled() and any(t.requires_grad for t in (p, u, k, w)):
        # the gradient carries the graph to the inputs; the exact Hessian is a constant of the
        # step (detached), so it is computed without recording one
        grad, _ = ReprojectionProblem(p, u, k, w, huber, min_depth).derivatives(
            pose, with_hessian=False
        )
        with torch.no_grad():
            _, hess = prob.derivatives(pose, exact=True)
        pose, status = implicit_newton_step(pose, status, grad, hess)
    converged = status <= int(PnPStatus.HESSIAN_NOT_PD)
    return PnPResult(pose.to(dtype), converged, cost.to(dtype), iters, status)


def weighted_epnp(
    points: torch.Tensor,
    pixels: torch.Tensor,
    intrinsics: torch.Tensor,
    weights: torch.Tensor | None = None,
    *,
    huber: float | None = None,
    min_depth: float = 1e-4,
    robust_iterations: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed-form weighted EPnP (no refinement, no gradient).

    Args: as :func:`solve_pnp` (same shapes); ``huber`` only affects candidate scoring and the
    ``robust_iterations`` IRLS re-solves.

    Returns:
        ``(cloud_to_camera (B, 4, 4) float64, found (B,) bool)``; where ``found`` is False
        (collinear or coincident weighted points, or no finite candidate) the pose is the identity.
    """
    with torch.no_grad():
        p, u, k, w, _ = _validate(
            points, pixels, intrinsics, weights, "geometry.epnp.weighted_epnp"
        )
        pose, _, found = _epnp_robust(
            ReprojectionProblem(p, u, k, w, huber, min_depth), robust_iterations
        )
        return pose, found


# --------------------------------------------------------------------------------------------
# EPnP internals (float64, no gradient)


def _epnp_robust(prob, robust_iterations):
    """Best EPnP start, then ``robust_iterations`` IRLS re-solves (Huber weights);
    ``(pose, cost, found)``."""
    pose, cost, found = _epnp_best(prob)
    for _ in range(robust_iterations):
        irls = prob.irls_weights(pose)
        cand, _, cand_found = _epnp_best(prob.with_weights(irls))
        cand_cost = prob.cost(cand)
        better = cand_found & (cand_cost < cost)
        pose = torch.where(better[:, None, None], cand, pose)
        cost = torch.where(better, cand_cost, cost)
        found = found | cand_found
    return pose, cost, found


def _epnp_best(prob):
    """Best EPnP candidate per sample: ``(pose (B, 4, 4), cost (B,), found (B,))``."""
    p, u, k, w = prob.points, prob.pixels, prob.k, prob.w
    b = p.shape[0]
    ones = torch.ones_like(u[..., :1])
    xn = (torch.cat([u, ones], dim=-1) @ torch.linalg.inv(k).transpose(1, 2))[..., :2]
    wsum = w.sum(1, keepdim=True)
    wn = w / wsum.clamp_min(1e-300)
    centroid = (wn[..., None] * p).sum(1)
    q = p - centroid[:, None]
    cov = (q * wn[..., None]).transpose(1, 2) @ q
    evals, evecs = torch.linalg.eigh(cov)
    evals, evecs = evals.flip(-1), evecs.flip(-1)  # descending
    degenerate = ~(evals[:, 1] > 1e-12 * evals[:, 0]) | ~(evals[:, 0] > 0)
    scale = evals.clamp_min(0).sqrt()
    scale = torch.maximum(scale, 1e-6 * scale[:, :1]).clamp_min(1e-150)
    coords = (q @ evecs) / scale[:, None, :]  # (B, N, 3) barycentric coordinates along the axes
    wp = (w[..., None] * p).transpose(1, 2)  # (B, 3, N)
    systems = []
    for nc in (4, 3):  # general: 4 control points; planar: 3 (drop the thinnest axis)
        a = coords[..., : nc - 1]
        alphas = torch.cat([1 - a.sum(-1, keepdim=True), a], dim=-1)  # (B, N, nc)
        ctrl = torch.cat(
            [
                centroid[:, None],
                centroid[:, None]
                + (scale[:, : nc - 1, None] * evecs[..., : nc - 1].transpose(1, 2)),
            ],
            dim=1,
        )
        # camera points are alphas @ C, so the weighted absolute orientation only needs
        # sum_i w_i alpha_i p_i^T and sum_i w_i alpha_i: O(nc^2) per candidate instead of O(N)
        awp = (wp @ alphas).transpose(1, 2)  # (B, nc, 3)
        aw = (w[..., None] * alphas).sum(1)  # (B, nc)
        systems.append((alphas, ctrl, awp, aw))
    candidates = []
    for (_, _, awp, aw), cam_ctrl in zip(
        systems, _control_points_in_camera(systems, xn, w), strict=True
    ):
        s, nc = cam_ctrl.shape[1:3]  # (B, S, nc, 3): S beta candidates
        flip = (aw[:, None, None, :] @ cam_ctrl)[..., 0, 2] < 0
        cam_ctrl = torch.where(flip[..., None, None], -cam_ctrl, cam_ctrl)
        # one weighted absolute orientation over every (sample, candidate)
        poses = _orientation_from_control_points(
            cam_ctrl.reshape(b * s, nc, 3),
            *(
                t[:, None].expand(b, s, *t.shape[1:]).reshape(b * s, *t.shape[1:])
                for t in (awp, aw, centroid, wsum[:, 0])
            ),
        )
        candidates.append(poses.view(b, s, 4, 4))
    if ((w > 0).sum(1) <= _P3P_MAX_POINTS).any():
        candidates.append(torch.stack(_p3p_candidates(p, xn, w), dim=1))
    poses = torch.cat(candidates, dim=1)  # (B, C, 4, 4)
    finite = torch.isfinite(poses).flatten(2).all(2)
    poses = torch.where(
        finite[..., None, None], poses, torch.eye(4, dtype=p.dtype, device=p.device)
    )
    costs = prob.broadcast().cost(poses)
    costs = torch.where(finite & torch.isfinite(costs), costs, torch.full_like(costs, float("inf")))
    best = costs.argmin(1)
    pose = poses[torch.arange(b, device=p.device), best]
    cost = costs.gather(1, best[:, None])[:, 0]
    found = torch.isfinite(cost) & ~degenerate
    eye = torch.eye(4, dtype=p.dtype, device=p.device).expand(b, 4, 4)
    pose = torch.where(found[:, None, None], pose, eye)
    return pose, cost, found


# Lepetit's linearised beta subsets: (system, products (k, l) of the betas solved for); system 0 is
# the general one (4 control points, a 4-dim kernel), 1 the planar one (3 control points, 2-dim)
_BETA_SUBSETS = (
    (0, ((0, 0), (0, 1), (0, 2), (0, 3))),  # [B11, B12, B13, B14]
    (0, ((0, 0), (0, 1), (1, 1))),  # [B11, B12, B22]
    (0, ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2))),  # [B11, B12, B22, B13, B23]
    (1, ((0, 0),)),  # planar [B11]
    (1, ((0, 0), (0, 1), (1, 1))),  # planar [B11, B12, B22]
)


def _control_points_in_camera(systems, xn, w):
    """Camera-frame control points per system ``[(B, 3, 4, 3), (B, 2, 3, 3)]``, one per beta
    candidate (Lepetit's subsets + GN).

    The general (4 control points, P = 6 distances, K = 4 kernel vectors) and the planar system
    (3, P = 3, K = 2) are solved together: the planar one is zero-padded to P = 6, K = 4, every
    subset's linearised system to 5 unknowns (zero columns: their solution is 0 and the others are
    those of the unpadded system), so the five subsets take one least-squares solve and one batched
    Gauss-Newton instead of five each.
    """
    b = xn.shape[0]
    xu, xv = xn[..., 0], xn[..., 1]
    grams, rhos, kernels = [], [], []
    for alphas, ctrl, _, _ in systems:
        nc = alphas.shape[-1]
        # M^T M = sum_i w_i (alpha_i alpha_i^T) kron Q_i with Q_i = [[1, 0, -x], [0, 1, -y], [-x,
        # -y, x^2 + y^2]]
        at = alphas.transpose(1, 2)
        g1, gx, gy, gr = (
            (at * f[:, None, :]) @ alphas for f in (w, -w * xu, -w * xv, w * (xu * xu + xv * xv))
        )
        zero = torch.zeros_like(g1)
        q = torch.stack(
            [
                torch.stack([g1, zero, gx], -1),
                torch.stack([zero, g1, gy], -1),
                torch.stack([gx, gy, gr], -1),
            ],
            -2,
        )  # (B, nc, nc, 3, 3)
        mtm = q.permute(0, 1, 3, 2, 4).reshape(b, 3 * nc, 3 * nc)
        _, vecs = torch.linalg.eigh(mtm)  # ascending eigenvalues
        n_kernel = 4 if nc == 4 else 2
        kernel = vecs[..., :n_kernel].transpose(1, 2).reshape(b, n_kernel, nc, 3)  # (B, K, nc, 3)
        ia, ib = torch.triu_indices(
            nc, nc, 1, device=xn.device
        )  # control-point pairs i < j, row-major
        rho = ((ctrl[:, ia] - ctrl[:, ib]) ** 2).sum(-1)  # (B, P) world control-point distances^2
        dv = kernel[:, :, ia] - kernel[:, :, ib]  # (B, K, P, 3)
        gram = torch.einsum("bkpi,blpi->bpkl", dv, dv)  # (B, P, K, K)
        pp, kk = gram.shape[1], gram.shape[2]
        grams.append(
            torch.nn.functional.pad(gram, (0, 4 - kk, 0, 4 - kk, 0, 6 - pp))
        )  # (B, 6, 4, 4)
        rhos.append(torch.nn.functional.pad(rho, (0, 6 - pp)))
        kernels.append(kernel)
    system = torch.tensor([s for s, _ in _BETA_SUBSETS], device=xn.device)
    gram = torch.stack(grams, 1)[:, system]  # (B, S, 6, 4, 4)
    rho = torch.stack(rhos, 1)[:, system]  # (B, S, 6)
    # the linearised systems: column c of subset s is (1 or 2) * gram[..., k, l] for its c-th
    # product
    index = torch.zeros(len(_BETA_SUBSETS), 5, dtype=torch.long)
    factor = torch.zeros(len(_BETA_SUBSETS), 5, dtype=gram.dtype)
    for s, (_, products) in enumerate(_BETA_SUBSETS):
        for c, (kk, ll) in enumerate(products):
            index[s, c], factor[s, c] = 4 * kk + ll, 1.0 if kk == ll else 2.0
    index, factor = index.to(xn.device), factor.to(xn.device)
    flat = gram.flatten(-2)  # (B, S, 6, 16)
    mat = (
        flat.gather(3, index[None, :, None, :].expand(b, -1, 6, -1)) * factor[None, :, None, :]
    )  # (B, S, 6, 5)
    x = _damped_lstsq(mat.flatten(0, 1), rho.flatten(0, 1)).view(b, len(_BETA_SUBSETS), 5)

    def sqrt_pos(v):
        return v.clamp_min(0).sqrt()

    zeros = torch.zeros(b, dtype=xn.dtype, device=xn.device)
    betas = []
    # subset 1: [B11, B12, B13, B14]
    x1 = x[:, 0, :4]
    neg = x1[:, 0] < 0
    x1 = torch.where(neg[:, None], -x1, x1)
    b1 = sqrt_pos(x1[:, 0])
    safe = torch.where(b1 > 0, b1, torch.ones_like(b1))
    betas.append(
        torch.stack([b1, x1[:, 1] / safe, x1[:, 2] / safe, x1[:, 3] / safe], dim=-1)
        * (b1 > 0)[:, None]
    )
    # subset 2: [B11, B12, B22]
    b1, b2 = _two_betas(x[:, 1])
    betas.append(torch.stack([b1, b2, zeros, zeros], dim=-1))
    # subset 3: [B11, B12, B22, B13, B23]
    x3 = x[:, 2]
    b1, b2 = _two_betas(x3)
    safe = torch.where(b1.abs() > 0, b1, torch.ones_like(b1))
    b3 = torch.where(b1.abs() > 0, x3[:, 3] / safe, zeros)
    betas.append(torch.stack([b1, b2, b3, zeros], dim=-1))
    # planar subset 1: [B11]
    betas.append(torch.stack([sqrt_pos(x[:, 3, 0].abs()), zeros, zeros, zeros], dim=-1))
    # planar subset 2: [B11, B12, B22]
    b1, b2 = _two_betas(x[:, 4])
    betas.append(torch.stack([b1, b2, zeros, zeros], dim=-1))
    beta = _gauss_newton_betas(
        torch.stack(betas, 1).flatten(0, 1), gram.flatten(0, 1), rho.flatten(0, 1)
    )
    beta = beta.view(b, len(_BETA_SUBSETS), 4)
    general = torch.einsum("bsk,bkci->bsci", beta[:, :3], kernels[0])
    planar = torch.einsum("bsk,bkci->bsci", beta[:, 3:, :2], kernels[1])
    return general, planar


def _two_betas(x):
    """(beta1, beta2) from [B11, B12, B22] as in Lepetit's reference implementation."""
    neg = x[:, 0] < 0
    b1 = torch.where(neg, (-x[:, 0]).clamp_min(0).sqrt(), x[:, 0].clamp_min(0).sqrt())
    b2 = torch.where(
        neg,
        torch.where(x[:, 2] < 0, (-x[:, 2]).clamp_min(0).sqrt(), 0 * b1),
        torch.where(x[:, 2] > 0, x[:, 2].clamp_min(0).sqrt(), 0 * b1),
    )
    b1 = torch.where(x[:, 1] < 0, -b1, b1)
    return b1, b2


def _damped_lstsq(mat, rhs):
    """``argmin |mat x - rhs|`` for ``mat (B, P, C)`` via normal equations with a 1e-12 relative
    ridge."""
    ata = mat.transpose(1, 2) @ mat
    ridge = 1e-12 * torch.diagonal(ata, dim1=1, dim2=2).sum(-1).clamp_min(1e-300)
    ata = ata + ridge[:, None, None] * torch.eye(ata.shape[-1], dtype=ata.dtype, device=ata.device)
    chol, info = torch.linalg.cholesky_ex(ata)
    chol = torch.where(
        (info == 0)[:, None, None],
        chol,
        torch.eye(ata.shape[-1], dtype=ata.dtype, device=ata.device),
    )
    out = torch.cholesky_solve(mat.transpose(1, 2) @ rhs[..., None], chol)[..., 0]
    return torch.where((info == 0)[:, None], out, torch.full_like(out, float("nan")))


def _gauss_newton_betas(beta, gram, rho, iterations: int = 5):
    """Refine betas on ``sum_p (beta^T G_p beta - rho_p)^2`` (GN with per-sample acceptance)."""

    def residual(bt):
        return ((gram @ bt[:, None, :, None])[..., 0] * bt[:, None, :]).sum(-1) - rho

    err = residual(beta)
    for _ in range(iterations):
        jac = 2 * (gram @ beta[:, None, :, None])[..., 0]  # (B, P, K)
        cand = beta + _damped_lstsq(jac, -err)
        cand_err = residual(cand)
        better = torch.isfinite(cand_err).all(-1) & ((cand_err**2).sum(-1) < (err**2).sum(-1))
        beta = torch.where(better[:, None], cand, beta)
        err = torch.where(better[:, None], cand_err, err)
    return beta


def _p3p_candidates(p, xn, w):
    """Up to 4 poses per triplet from Grunert's P3P (Haralick et al. 1994) on the highest-weight
    points.

    Two triplets (ranks 1-2-3 and 2-3-4 by weight); they make N = 4 (where the EPnP kernel is
    four-dimensional and the linearised betas are poor) exact. Invalid roots give NaN poses.
    """
    order = torch.sort(-w, dim=1, stable=True).indices
    bearings = torch.nn.functional.normalize(
        torch.cat([xn, torch.ones_like(xn[..., :1])], dim=-1), dim=-1
    )
    out = []
    for triplet in ((0, 1, 2), (1, 2, 3)):
        idx = order[:, list(triplet)]
        world = torch.gather(p, 1, idx[..., None].expand(-1, -1, 3))
        j = torch.gather(bearings, 1, idx[..., None].expand(-1, -1, 3))
        a2 = ((world[:, 1] - world[:, 2]) ** 2).sum(-1)
        b2 = ((world[:, 0] - world[:, 2]) ** 2).sum(-1).clamp_min(1e-300)
        c2 = ((world[:, 0] - world[:, 1]) ** 2).sum(-1)
        ca = (j[:, 1] * j[:, 2]).sum(-1)
        cb = (j[:, 0] * j[:, 2]).sum(-1)
        cg = (j[:, 0] * j[:, 1]).sum(-1)
        q = (a2 - c2) / b2
        coeffs = torch.stack(
            [
                (q - 1) ** 2 - 4 * c2 / b2 * ca**2,
                4 * (q * (1 - q) * cb - (1 - (a2 + c2) / b2) * ca * cg + 2 * c2 / b2 * ca**2 * cb),
                2
                * (
                    q**2
                    - 1
                    + 2 * q**2 * cb**2
                    + 2 * (b2 - c2) / b2 * ca**2
                    - 4 * (a2 + c2) / b2 * ca * cb * cg
                    + 2 * (b2 - a2) / b2 * cg**2
                ),
                4 * (-q * (1 + q) * cb + 2 * a2 / b2 * cg**2 * cb - (1 - (a2 + c2) / b2) * ca * cg),
                (1 + q) ** 2 - 4 * a2 / b2 * cg**2,
            ],
            dim=-1,
        )  # (B, 5), highest power first
        roots = _quartic_real_roots(coeffs)  # (B, 4)
        for r in range(4):
            v = roots[:, r]
            den = 2 * (cg - v * ca)
            u = ((q - 1) * v**2 - 2 * q * cb * v + 1 + q) / den
            s1 = (c2 / (1 + u**2 - 2 * u * cg)).sqrt()
            depths = torch.stack([s1, u * s1, v * s1], dim=-1)
            cam = depths[..., None] * j
            ok = (depths > 0).all(-1) & torch.isfinite(cam).flatten(1).all(-1)
            cam = torch.where(ok[:, None, None], cam, torch.zeros_like(cam))
            pose = _weighted_absolute_orientation(world, cam, torch.ones_like(cam[..., 0]))
            out.append(torch.where(ok[:, None, None], pose, torch.full_like(pose, float("nan"))))
    return out


def _quartic_real_roots(coeffs):
    """Real parts of the 4 roots of ``coeffs (B, 5)`` (companion eigenvalues + 2 Newton
    polishes)."""
    lead = coeffs[:, :1]
    lead = torch.where(
        lead.abs() > 1e-12 * coeffs.abs().amax(1, keepdim=True),
        lead,
        torch.full_like(lead, 1e-12) * coeffs.abs().amax(1, keepdim=True).clamp_min(1e-300),
    )
    monic = coeffs[:, 1:] / lead
    b = coeffs.shape[0]
    comp = torch.zeros(b, 4, 4, dtype=coeffs.dtype, device=coeffs.device)
    comp[:, 0, :] = -monic
    comp[:, 1, 0] = comp[:, 2, 1] = comp[:, 3, 2] = 1
    comp = torch.nan_to_num(comp, nan=0.0, posinf=0.0, neginf=0.0)
    roots = torch.linalg.eigvals(comp).real
    poly = torch.cat([torch.ones_like(lead), monic], dim=1)
    for _ in range(2):
        val = (
            ((poly[:, :1] * roots + poly[:, 1:2]) * roots + poly[:, 2:3]) * roots + poly[:, 3:4]
        ) * roots + poly[:, 4:5]
        der = (
            (4 * poly[:, :1] * roots + 3 * poly[:, 1:2]) * roots + 2 * poly[:, 2:3]
        ) * roots + poly[:, 3:4]
        newton = roots - val / torch.where(der.abs() > 0, der, torch.ones_like(der))
        roots = torch.where(torch.isfinite(newton), newton, roots)
    return roots


def _orientation_from_control_points(cam_ctrl, awp, aw, centroid, wsum):
    """Weighted absolute orientation between ``p_i`` and ``alpha_i @ cam_ctrl`` from the sums
    ``awp = sum w alpha p^T (B, nc, 3)``, ``aw = sum w alpha (B, nc)``; NaN pose for non-finite
    input."""
    ok = torch.isfinite(cam_ctrl).flatten(1).all(-1)
    cam_ctrl = torch.where(ok[:, None, None], cam_ctrl, torch.zeros_like(cam_ctrl))
    wsum = wsum.clamp_min(1e-300)
    mu_d = (aw[:, None, :] @ cam_ctrl)[:, 0] / wsum[:, None]
    cov = (
        cam_ctrl.transpose(1, 2) @ awp / wsum[:, None, None]
        - mu_d[:, :, None] * centroid[:, None, :]
    )
    pose = _rotation_translation(cov, centroid, mu_d)
    return torch.where(ok[:, None, None], pose, torch.full_like(pose, float("nan")))


def _weighted_absolute_orientation(src, dst, w):
    """Rigid ``(B, 4, 4)`` minimising ``sum w |R src + t - dst|^2`` (Kabsch / Umeyama, no scale)."""
    wn = w / w.sum(1, keepdim=True).clamp_min(1e-300)
    mu_s = (wn[..., None] * src).sum(1)
    mu_d = (wn[..., None] * dst).sum(1)
    cov = ((dst - mu_d[:, None]) * wn[..., None]).transpose(1, 2) @ (src - mu_s[:, None])
    return _rotation_translation(cov, mu_s, mu_d)


def _rotation_translation(cov, mu_s, mu_d):
    """Rotation from the cross-covariance ``sum w (dst - mu_d)(src - mu_s)^T`` (SVD, det fixed) and
    translation."""
    uu, _, vh = torch.linalg.svd(cov)
    d = torch.linalg.det(uu @ vh)
    s = torch.ones_like(mu_s)
    s[:, 2] = torch.where(d < 0, -1.0, 1.0)
    rot = (uu * s[:, None, :]) @ vh
    trans = mu_d - (rot @ mu_s[..., None])[..., 0]
    out = torch.zeros(cov.shape[0], 4, 4, dtype=cov.dtype, device=cov.device)
    out[:, :3, :3] = rot
    out[:, :3, 3] = trans
    out[:, 3, 3] = 1
    return out


def _validate(points, pixels, intrinsics, weights, where):
    """Check shapes / values; return float64 ``(points, pixels, K (B, 3, 3), weights, dtype)``."""
    check_tensors(where, points=points, pixels=pixels, intrinsics=intrinsics)
    if points.ndim != 3 or points.shape[-1] != 3:
        raise InputError(where, f"points must be (B, N, 3), got shape {tuple(points.shape)}")
    b, n = points.shape[:2]
    if tuple(pixels.shape) != (b, n, 2):
        raise InputError(
            where, f"pixels must be ({b}, {n}, 2) to match points, got {tuple(pixels.shape)}"
        )
    if n < 4:
        raise InputError(where, f"need at least 4 correspondences, got N = {n}")
    if weights is None:
        weights = torch.ones(b, n, dtype=points.dtype, device=points.device)
    elif tuple(weights.shape) != (b, n):
        raise InputError(where, f"weights must be ({b}, {n}), got {tuple(weights.shape)}")
    check_finite(where, points=points, pixels=pixels, weights=weights)
    check_nonnegative(where, weights)
    k = check_intrinsics(intrinsics, b, where)
    return (
        points.to(torch.float64),
        pixels.to(torch.float64),
        k,
        weights.to(torch.float64),
        points.dtype,
    )
