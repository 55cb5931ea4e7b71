"""EPro-PnP's KL pose loss: the Monte-Carlo log Z against the Laplace integral, the weight-scaling
identity of its gradient, seeding, and +Diff. PnP with diffpnp.loss=epro."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from mincd_bench.errors import InputError
from mincd_bench.geometry.epnp import solve_pnp
from mincd_bench.geometry.reprojection import reprojection_cost, reprojection_derivatives
from mincd_bench.losses.epro import epro_kl_loss
from tests.geometry.pnp_problems import K, random_problems


def _problem(noise=1.0, n=60, seed=3):
    points, pixels, gt, _ = random_problems(1, n, noise=noise, seed=seed)
    weights = torch.full((n,), 0.5, dtype=torch.float64)
    center = solve_pnp(points, pixels, K, weights[None]).cloud_to_camera[0]
    return points[0], pixels[0], weights, center, gt[0]


def _laplace_log_z(points, pixels, weights, center):
    """log of integral exp(-c / 2) for the quadratic expansion of c at its minimum: -c0/2 + 3 log 2
    pi - log det(H/2)/2."""
    c0 = reprojection_cost(center[None], points[None], pixels[None], K, weights[None])[0]
    _, h = reprojection_derivatives(
        center[None], points[None], pixels[None], K, weights[None], exact=False
    )
    return -0.5 * c0 + 3 * math.log(2 * math.pi) - 0.5 * torch.logdet(0.5 * h[0]), c0


def test_monte_carlo_log_z_matches_the_laplace_integral_at_the_mode():
    points, pixels, weights, center, _ = _problem()
    log_z, c0 = _laplace_log_z(points, pixels, weights, center)
    g = torch.Generator().manual_seed(0)
    # with T_gt = T_hat the loss is c0 / 2 + log Z = 3 log 2 pi - log det(H / 2) / 2 for a quadratic
    # cost
    loss = epro_kl_loss(points, pixels, K, weights, center, center, samples=4096, generator=g)
    assert loss.item() == pytest.approx((0.5 * c0 + log_z).item(), abs=5e-4)
    # a GT pose 1 cm off adds exactly half its extra cost (same draws)
    off = center.clone()
    off[0, 3] += 0.01
    loss_off = epro_kl_loss(
        points,
        pixels,
        K,
        weights,
        center,
        off,
        samples=4096,
        generator=torch.Generator().manual_seed(0),
    )
    extra = reprojection_cost(off[None], points[None], pixels[None], K, weights[None])[0] - c0
    assert (loss_off - loss).item() == pytest.approx(0.5 * extra.item(), rel=1e-12)


def test_weight_gradient_obeys_the_scaling_identity():
    """d L / d s at w -> s w, s = 1: c(T_gt) / 2 - E_p[c / 2] = c(T_gt) / 2 - c0 / 2 - 3 (6 dof,
    Gaussian)."""
    points, pixels, weights, center, gt = _problem()
    w = weights.clone().requires_grad_()
    loss = epro_kl_loss(
        points, pixels, K, w, center, gt, samples=4096, generator=torch.Generator().manual_seed(1)
    )
    loss.backward()
    c_gt = reprojection_cost(gt[None], points[None], pixels[None], K, weights[None])[0]
    _, c0 = _laplace_log_z(points, pixels, weights, center)
    assert (w.grad * weights).sum().item() == pytest.approx(
        (0.5 * c_gt - 0.5 * c0 - 3.0).item(), abs=0.02
    )
    assert torch.isfinite(w.grad).all()


def test_seeded_draws_and_bad_arguments():
    points, pixels, weights, center, gt = _problem()
    a = epro_kl_loss(
        points,
        pixels,
        K,
        weights,
        center,
        gt,
        samples=64,
        generator=torch.Generator().manual_seed(5),
    )
    b = epro_kl_loss(
        points,
        pixels,
        K,
        weights,
        center,
        gt,
        samples=64,
        generator=torch.Generator().manual_seed(5),
    )
    assert a.item() == b.item()
    with pytest.raises(InputError, match="diffpnp.epro_samples"):
        epro_kl_loss(points, pixels, K, weights, center, gt, samples=0)
    with pytest.raises(InputError, match="diffpnp.epro_proposal_scale"):
        epro_kl_loss(points, pixels, K, weights, center, gt, proposal_scale=0.0)


def test_diffpnp_with_the_epro_loss_reaches_the_scores():
    from mincd_bench.config import load_config
    from mincd_bench.data.batch import collate
    from mincd_bench.methods.diffpnp import DiffPnPMethod
    from tests.methods.test_diffpnp import correspondences_output
    from tests.models.test_matr import synthetic_pair

    cfg = load_config("smoke", ["diffpnp.loss=epro", "diffpnp.epro_samples=256"])
    method = DiffPnPMethod(cfg)
    sample = synthetic_pair(cfg)
    out, img, pcd = correspondences_output(sample, 40, noise_px=1.0)
    losses = method.extra_losses([out], collate([sample]))
    assert losses.logged["pnp_valid"].item() == 1.0 and torch.isfinite(losses.added["pose_loss"])
    losses.added["pose_loss"].backward()
    assert img.grad.abs().sum() > 0 and pcd.grad.abs().sum() > 0
    # the default is Eq. (4); another value is refused
    assert str(load_config("smoke").diffpnp.loss) == "pnp"
    bad = copy.deepcopy(cfg)
    bad.diffpnp.loss = "kl"
    with pytest.raises(InputError, match="diffpnp.loss"):
        DiffPnPMethod(bad)
