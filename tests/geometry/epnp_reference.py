"""The EPnP start as it was before its beta subsets and candidates were batched, frozen: the
reference ``tests/geometry/test_epnp.py`` compares :func:`mincd_bench.geometry.epnp._epnp_best` with
(one Gauss-Newton and one absolute orientation per beta candidate)."""

import torch

from mincd_bench.geometry.epnp import (
    _P3P_MAX_POINTS,
    _orientation_from_control_points,
    _p3p_candidates,
)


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
    candidates = []
    wp = (w[..., None] * p).transpose(1, 2)  # (B, 3, N)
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
        for cam_ctrl in _control_points_in_camera(alphas, ctrl, xn, w):
            flip = (aw[:, None, :] @ cam_ctrl)[:, 0, 2] < 0
            cam_ctrl = torch.where(flip[:, None, None], -cam_ctrl, cam_ctrl)
            candidates.append(
                _orientation_from_control_points(cam_ctrl, awp, aw, centroid, wsum[:, 0])
            )
    if ((w > 0).sum(1) <= _P3P_MAX_POINTS).any():
        candidates.extend(_p3p_candidates(p, xn, w))
    poses = torch.stack(candidates, dim=1)  # (B, C, 4, 4)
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


def _control_points_in_camera(alphas, ctrl, xn, w):
    """Camera-frame control points ``(B, nc, 3)`` for each beta candidate (Lepetit's subsets +
    GN)."""
    b, n, nc = alphas.shape
    # M^T M = sum_i w_i (alpha_i alpha_i^T) kron Q_i with Q_i = [[1, 0, -x], [0, 1, -y], [-x, -y,
    # x^2 + y^2]]
    xu, xv = xn[..., 0], xn[..., 1]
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
    pairs = [(i, j) for i in range(nc) for j in range(i + 1, nc)]
    ia = torch.tensor([i for i, _ in pairs], device=alphas.device)
    ib = torch.tensor([j for _, j in pairs], device=alphas.device)
    rho = ((ctrl[:, ia] - ctrl[:, ib]) ** 2).sum(-1)  # (B, P) world control-point distances^2
    dv = kernel[:, :, ia] - kernel[:, :, ib]  # (B, K, P, 3)
    gram = torch.einsum("bkpi,blpi->bpkl", dv, dv)  # (B, P, K, K)

    def lsq(columns):  # columns: list of (k, l) products -> solve sum_c x_c coef_c = rho
        mat = torch.stack(
            [gram[:, :, a, c] * (1 if a == c else 2) for a, c in columns], dim=-1
        )  # (B, P, C)
        return _damped_lstsq(mat, rho)

    def sqrt_pos(x):
        return x.clamp_min(0).sqrt()

    out = []
    zeros = torch.zeros(b, dtype=alphas.dtype, device=alphas.device)
    if nc == 4:
        # subset 1: [B11, B12, B13, B14]
        x = lsq([(0, 0), (0, 1), (0, 2), (0, 3)])
        neg = x[:, 0] < 0
        x = torch.where(neg[:, None], -x, x)
        b1 = sqrt_pos(x[:, 0])
        safe = torch.where(b1 > 0, b1, torch.ones_like(b1))
        out.append(
            torch.stack([b1, x[:, 1] / safe, x[:, 2] / safe, x[:, 3] / safe], dim=-1)
            * (b1 > 0)[:, None]
        )
    else:
        # planar subset 1: [B11]
        x = lsq([(0, 0)])
        out.append(torch.stack([sqrt_pos(x[:, 0].abs()), zeros], dim=-1))
    # subset 2: [B11, B12, B22]
    x2 = lsq([(0, 0), (0, 1), (1, 1)])
    b1, b2 = _two_betas(x2)
    out.append(torch.stack([b1, b2] + [zeros] * (n_kernel - 2), dim=-1))
    if nc == 4:
        # subset 3: [B11, B12, B22, B13, B23]
        x3 = lsq([(0, 0), (0, 1), (1, 1), (0, 2), (1, 2)])
        b1, b2 = _two_betas(x3)
        safe = torch.where(b1.abs() > 0, b1, torch.ones_like(b1))
        b3 = torch.where(b1.abs() > 0, x3[:, 3] / safe, zeros)
        out.append(torch.stack([b1, b2, b3, zeros], dim=-1))
    return [
        torch.einsum("bk,bkci->bci", _gauss_newton_betas(beta, gram, rho), kernel) for beta in out
    ]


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
