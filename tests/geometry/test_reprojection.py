"""The reprojection cost: closed-form derivatives against autograd, LM on it."""

import torch

from mincd_bench.geometry.lm import PnPStatus
from mincd_bench.geometry.reprojection import (
    levenberg_marquardt,
    reprojection_cost,
    reprojection_derivatives,
)
from mincd_bench.geometry.se3 import se3_exp

from .pnp_problems import K, pose_errors, random_problems


def test_closed_form_derivatives_match_autograd():
    points, pixels, pose, _ = random_problems(3, 12, noise=3.0, outliers=0.3, seed=7)
    weights = torch.rand(3, 12, generator=torch.Generator().manual_seed(8))
    near = se3_exp(0.02 * torch.randn(3, 6, generator=torch.Generator().manual_seed(9))) @ pose
    for huber in (None, 2.0):
        delta = torch.zeros(3, 6, requires_grad=True)
        cost = reprojection_cost(se3_exp(delta) @ near, points, pixels, K, weights, huber=huber)
        (grad,) = torch.autograd.grad(cost.sum(), delta, create_graph=True)
        hess = torch.stack(
            [torch.autograd.grad(grad[:, i].sum(), delta, retain_graph=True)[0] for i in range(6)],
            1,
        )
        g, h = reprojection_derivatives(near, points, pixels, K, weights, huber=huber)
        assert torch.allclose(g, grad, rtol=1e-9, atol=1e-9 * grad.abs().max().item())
        assert torch.allclose(h, hess, rtol=1e-9, atol=1e-10 * hess.abs().max().item())


def test_gauss_newton_hessian_matches_autograd_jacobians_at_the_depth_clamp():
    """``exact=False``: ``2 sum w J^T (rho' I + 2 rho'' r r^T) J`` with ``J`` the autograd Jacobian
    of the residuals; one point sits at the depth clamp (no depth derivative there)."""
    from mincd_bench.geometry.reprojection import reprojection_residuals

    points, pixels, pose, _ = random_problems(2, 9, noise=3.0, outliers=0.3, seed=11)
    weights = torch.rand(2, 9, generator=torch.Generator().manual_seed(12))
    near = se3_exp(0.02 * torch.randn(2, 6, generator=torch.Generator().manual_seed(13))) @ pose
    cam = torch.tensor([0.1, 0.2, 3e-5, 1.0], dtype=torch.float64)  # |z| < min_depth
    points[1, 4] = torch.linalg.solve(near[1], cam)[:3]
    for huber in (None, 2.0):
        delta = torch.zeros(2, 6)
        jac = torch.autograd.functional.jacobian(
            lambda d: reprojection_residuals(se3_exp(d) @ near, points, pixels, K), delta
        )  # (2, 9, 2, 2, 6): sample, point, u/v, sample, delta
        j = torch.stack([jac[i, :, :, i] for i in range(2)])  # (2, 9, 2, 6)
        r = reprojection_residuals(near, points, pixels, K)
        s2 = (r * r).sum(-1)
        if huber is None:
            rho1, rho2 = torch.ones_like(s2), torch.zeros_like(s2)
        else:
            rho1 = torch.where(s2 <= huber**2, 1.0, huber / s2.sqrt())
            rho2 = torch.where(s2 <= huber**2, 0.0, -huber / (2 * s2 * s2.sqrt()))
        inner = rho1[..., None, None] * torch.eye(2) + 2 * rho2[..., None, None] * (
            r[..., :, None] * r[..., None, :]
        )
        want = 2 * torch.einsum("bn,bnki,bnkl,bnlj->bij", weights, j, inner, j)
        want_g = 2 * torch.einsum("bn,bnki,bnk->bi", weights * rho1, j, r)
        g, h = reprojection_derivatives(near, points, pixels, K, weights, huber=huber, exact=False)
        torch.testing.assert_close(g, want_g, rtol=1e-10, atol=1e-10 * want_g.abs().max().item())
        torch.testing.assert_close(h, want, rtol=1e-10, atol=1e-10 * want.abs().max().item())


def test_lm_public_entry_refines_a_perturbed_pose():
    points, pixels, pose, _ = random_problems(2, 15, seed=18)
    start = se3_exp(0.05 * torch.ones(2, 6)) @ pose
    out, cost, iters, status = levenberg_marquardt(start, points, pixels, K, torch.ones(2, 15))
    assert (status == PnPStatus.OK).all() and (iters > 1).all() and cost.max() < 1e-15
    assert pose_errors(out, pose)[0].max() < 1e-9


def test_the_cost_path_residuals_are_the_projections_for_candidates_and_at_the_clamp():
    """``ReprojectionProblem.residuals`` (``[K0 R, K0 t] [p; 1]`` in one matmul, what costs use)
    against :class:`_Projection`'s (``x / z`` through K, what derivatives use), for one pose per
    sample and for several candidates per sample, with points at +-0 and inside the depth clamp."""
    from mincd_bench.geometry.reprojection import ReprojectionProblem

    points, pixels, pose, _ = random_problems(3, 40, noise=2.0, seed=21)
    k = K.expand(3, 3, 3).clone()
    k[1, 0, 1] = 0.7  # a skewed camera
    for i, z in enumerate((0.0, -0.0, 5e-5, -5e-5)):
        cam = torch.tensor([0.3, -0.2, z, 1.0], dtype=torch.float64)
        points[0, i] = torch.linalg.solve(pose[0], cam)[:3]
    prob = ReprojectionProblem(points, pixels, k, torch.ones(3, 40), None, 1e-4)
    candidates = torch.stack(
        [pose, se3_exp(0.1 * torch.ones(3, 6)) @ pose, se3_exp(-0.2 * torch.ones(3, 6)) @ pose], 1
    )
    for problem, poses in ((prob, pose), (prob.broadcast(), candidates)):
        proj = problem.project(poses)
        r_u, r_v = problem.residuals(poses)
        scale = max(proj.r_u.abs().max().item(), proj.r_v.abs().max().item())
        torch.testing.assert_close(r_u, proj.r_u, rtol=0, atol=1e-13 * scale)
        torch.testing.assert_close(r_v, proj.r_v, rtol=0, atol=1e-13 * scale)
