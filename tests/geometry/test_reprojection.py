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


def test_lm_public_entry_refines_a_perturbed_pose():
    points, pixels, pose, _ = random_problems(2, 15, seed=18)
    start = se3_exp(0.05 * torch.ones(2, 6)) @ pose
    out, cost, iters, status = levenberg_marquardt(start, points, pixels, K, torch.ones(2, 15))
    assert (status == PnPStatus.OK).all() and (iters > 1).all() and cost.max() < 1e-15
    assert pose_errors(out, pose)[0].max() < 1e-9
