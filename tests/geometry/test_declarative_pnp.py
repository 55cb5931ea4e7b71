"""Declarative blind-PnP layer: angular cost derivatives, recovery, implicit gradient to W,
flags."""

import cv2
import pytest
import torch
from torch.autograd import gradcheck

from mincd_bench.errors import InputError
from mincd_bench.geometry.declarative_pnp import (
    AngularProblem,
    angular_cost,
    declarative_pnp,
    pixels_to_bearings,
)
from mincd_bench.geometry.lm import PnPStatus, lm_on_se3
from mincd_bench.geometry.reprojection import ReprojectionProblem
from mincd_bench.geometry.se3 import se3_exp
from mincd_bench.geometry.sinkhorn import sinkhorn

from .pnp_problems import K, pose_errors, random_problems


def _permuted(b, n, seed, noise=0.0, planar=False):
    """Pixels in a shuffled order: W = the permutation matrix is the true soft assignment."""
    points, pixels, pose, _ = random_problems(b, n, noise=noise, planar=planar, seed=seed)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    w = torch.zeros(b, n, n)
    w[:, torch.arange(n), perm] = 1.0 / n
    return w, pixels[:, perm], points, pose


def _soft(w, seed, spread=0.2):
    g = torch.Generator().manual_seed(seed)
    return w * (1 - spread) + spread * torch.rand(w.shape, generator=g) / (w.shape[1] * w.shape[2])


def test_shortcut_cost_and_closed_form_derivatives_match_autograd():
    w, pixels, points, pose = _permuted(2, 9, seed=0, noise=2.0)
    w = _soft(w, seed=1)
    bearings = pixels_to_bearings(pixels, K)
    assert torch.allclose(bearings.norm(dim=-1), torch.ones(2, 9))
    near = se3_exp(0.05 * torch.randn(2, 6, generator=torch.Generator().manual_seed(2))) @ pose
    delta = torch.zeros(2, 6, requires_grad=True)
    cost = angular_cost(se3_exp(delta) @ near, w, bearings, points)
    (grad,) = torch.autograd.grad(cost.sum(), delta, create_graph=True)
    hess = torch.stack(
        [torch.autograd.grad(grad[:, i].sum(), delta, retain_graph=True)[0] for i in range(6)], 1
    )
    g, h = AngularProblem(w, bearings, points).derivatives(near)
    assert torch.allclose(g, grad, atol=1e-13) and torch.allclose(h, hess, atol=1e-12)


@pytest.mark.parametrize("planar", [False, True])
def test_noise_free_recovery_from_ransac_start(planar):
    w, pixels, points, pose = _permuted(3, 20, seed=3, planar=planar)
    res = declarative_pnp(w, pixels, points, K)
    rot, trans = pose_errors(res.cloud_to_camera, pose)
    assert res.converged.all() and rot.max() < 1e-9 and trans.max() < 1e-9
    assert res.cost.max() < 1e-15


def test_soft_weights_reach_a_stationary_point_better_than_the_start():
    w, pixels, points, pose = _permuted(2, 30, seed=4, noise=1.0)
    w = _soft(w, seed=5)
    start = se3_exp(0.02 * torch.ones(2, 6)) @ pose
    res = declarative_pnp(w, pixels, points, K, start=start)
    bearings = pixels_to_bearings(pixels, K)
    g, h = AngularProblem(w, bearings, points).derivatives(res.cloud_to_camera)
    assert res.converged.all() and g.abs().max() < 1e-12
    assert (torch.linalg.eigvalsh(h) > 0).all()
    assert (res.cost < angular_cost(start, w, bearings, points)).all()
    # the RANSAC start reaches the same optimum
    assert torch.allclose(
        declarative_pnp(w, pixels, points, K).cloud_to_camera, res.cloud_to_camera, atol=1e-9
    )


def test_ransac_failure_falls_back_to_weighted_epnp_and_is_deterministic(monkeypatch):
    w, pixels, points, pose = _permuted(2, 12, seed=6)
    with monkeypatch.context() as patch:
        patch.setattr(cv2, "solvePnPRansac", lambda *args, **kwargs: (False, None, None, None))
        res = declarative_pnp(w, pixels, points, K)
    assert res.converged.all() and pose_errors(res.cloud_to_camera, pose)[0].max() < 1e-9
    a = declarative_pnp(_soft(w, 7, 0.5), pixels, points, K, seed=3)
    b = declarative_pnp(_soft(w, 7, 0.5), pixels, points, K, seed=3)
    assert torch.equal(a.cloud_to_camera, b.cloud_to_camera)


def test_gradcheck_to_weights():
    w, pixels, points, pose = _permuted(2, 6, seed=8, noise=2.0)
    w = torch.cat(
        [
            _soft(w, seed=9, spread=0.3),
            torch.rand(2, 6, 1, generator=torch.Generator().manual_seed(0)) / 50,
        ],
        2,
    )  # M = 6, N = 7
    points = torch.cat([points, points[:, :1] + 0.3], 1)
    start = se3_exp(0.01 * torch.ones(2, 6)) @ pose

    def layer(w):
        return declarative_pnp(
            w, pixels, points, K, start=start, max_jacobian_norm=None, xtol=1e-13
        ).cloud_to_camera

    assert gradcheck(layer, (w.clone().requires_grad_(),), eps=1e-6, atol=1e-6, rtol=1e-5)


def test_implicit_gradient_matches_autograd_through_unrolled_newton():
    w, pixels, points, pose = _permuted(1, 8, seed=10, noise=1.0)
    w = _soft(w, seed=11).requires_grad_()
    target = torch.randn(4, 4, generator=torch.Generator().manual_seed(12))
    res = declarative_pnp(w, pixels, points, K, max_jacobian_norm=None, xtol=1e-13)
    (implicit,) = torch.autograd.grad((res.cloud_to_camera * target).sum(), w)
    bearings = pixels_to_bearings(pixels, K)
    t = se3_exp(0.02 * torch.ones(1, 6)) @ res.cloud_to_camera.detach()
    for _ in range(25):
        g, h = AngularProblem(w, bearings, points).derivatives(t)
        t = se3_exp(-torch.linalg.solve(h, g)) @ t
    assert torch.allclose(t, res.cloud_to_camera, atol=1e-12)
    (unrolled,) = torch.autograd.grad((t * target).sum(), w)
    assert torch.allclose(implicit, unrolled, rtol=1e-7, atol=1e-9 * unrolled.abs().max().item())


def test_jacobian_clipping_bounds_each_column():
    w, pixels, points, pose = _permuted(1, 10, seed=13, noise=1.0)
    w = _soft(w, seed=14).requires_grad_()
    grads = {}
    for clip in (None, 1e9, 1e-3):
        res = declarative_pnp(w, pixels, points, K, max_jacobian_norm=clip)
        (grads[clip],) = torch.autograd.grad(res.cloud_to_camera[:, :3, 3].sum(), w)
    assert torch.allclose(grads[None], grads[1e9])
    # |dL/dw_ij| = |g^T Dy_ij| <= |g| |Dy_ij| <= |g| * clip with |g| = |dL/ddelta| (here about 1-2)
    assert grads[1e-3].abs().max() < 1e-3 * 10 < grads[None].abs().max()


def test_sinkhorn_weights_end_to_end_float32():
    w, pixels, points, pose = _permuted(2, 40, seed=15, noise=1.0)
    scores = (
        (8.0 * w * 40 + torch.randn(w.shape, generator=torch.Generator().manual_seed(16)))
        .float()
        .requires_grad_()
    )
    plan = sinkhorn(scores, iterations=30)
    res = declarative_pnp(plan, pixels.float(), points.float(), K.float())
    assert res.cloud_to_camera.dtype == torch.float32 and res.converged.all()
    assert pose_errors(res.cloud_to_camera.double(), pose)[0].max() < 0.05
    res.cloud_to_camera.sum().backward()
    assert torch.isfinite(scores.grad).all() and scores.grad.abs().sum() > 0


def test_too_few_weights_is_flagged_with_identity_and_zero_gradient():
    w, pixels, points, pose = _permuted(2, 8, seed=17)
    w[1] = 0
    w[1, 0, :3] = 0.3  # three positive entries only
    w = w.requires_grad_()
    res = declarative_pnp(w, pixels, points, K)
    assert res.status.tolist() == [PnPStatus.OK, PnPStatus.TOO_FEW_POINTS]
    assert res.converged.tolist() == [True, False]
    assert torch.equal(res.cloud_to_camera[1].detach(), torch.eye(4)) and torch.isinf(res.cost[1])
    res.cloud_to_camera.sum().backward()
    assert torch.isfinite(w.grad).all() and torch.equal(w.grad[1], torch.zeros(8, 8))


@pytest.mark.parametrize(
    "over, message",
    [
        (dict(weights=torch.zeros(8, 8)), r"weights must be \(B, M, N\)"),
        (dict(pixels=torch.zeros(1, 7, 2)), "pixels must be"),
        (dict(points=torch.zeros(1, 8, 2)), "points must be"),
        (dict(weights=torch.ones(1, 3, 8) / 24, pixels=torch.zeros(1, 3, 2)), "at least 4 pixels"),
        (dict(weights=torch.full((1, 8, 8), float("nan"))), "weights contain NaN"),
        (dict(points=torch.full((1, 8, 3), float("inf"))), "points contain NaN"),
        (dict(weights=-torch.ones(1, 8, 8)), "non-negative"),
        (dict(intrinsics=torch.zeros(3, 3)), "fx > 0"),
        (dict(intrinsics=torch.full((3, 3), float("nan"))), "intrinsics contain NaN"),
        (dict(start=torch.eye(3)), "start must be"),
    ],
)
def test_bad_input(over, message):
    w, pixels, points, _ = _permuted(1, 8, seed=18)
    args = dict(weights=w, pixels=pixels, points=points, intrinsics=K)
    args.update(over)
    with pytest.raises(InputError, match="declarative_pnp.*" + message):
        declarative_pnp(**args)


def test_lm_reusing_derivatives_after_rejected_steps_equals_recomputing_them(monkeypatch):
    """Issue 12 item 2: lm_on_se3 reuses the derivatives after an iteration that accepted no step;
    the result (pose, cost, iterations, status and the implicit gradient) equals recomputing
    them."""
    import mincd_bench.geometry.declarative_pnp as dp

    w, pixels, points, pose = _permuted(2, 25, seed=0, noise=3.0)
    w = _soft(w, seed=1, spread=0.9).requires_grad_()
    start = (
        se3_exp(
            0.6 * torch.randn(2, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
        )
        @ pose
    )
    results, calls = [], []
    for reuse in (False, True):
        count = {"n": 0}

        def lm(*args, _reuse=reuse, _count=count, **kwargs):
            derivatives = args[2]

            def counted(pose):
                _count["n"] += 1
                return derivatives(pose)

            return lm_on_se3(
                args[0], args[1], counted, *args[3:], reuse_derivatives=_reuse, **kwargs
            )

        monkeypatch.setattr(dp, "lm_on_se3", lm)
        res = declarative_pnp(w, pixels, points, K, start=start)
        (grad,) = torch.autograd.grad(
            (res.cloud_to_camera * torch.arange(16.0).reshape(4, 4)).sum(), w
        )
        results.append((res, grad))
        calls.append(count["n"])
    (a, ga), (b, gb) = results
    for x, y in (
        (a.cloud_to_camera, b.cloud_to_camera),
        (a.cost, b.cost),
        (a.iterations, b.iterations),
        (a.status, b.status),
        (ga, gb),
    ):
        assert torch.equal(x, y)
    assert (
        calls[1] < calls[0]
    )  # some steps were rejected here: their derivatives were not recomputed
    # the reprojection LM of the +Diff. PnP layer: same equality
    pts, pix, pose, _ = random_problems(3, 15, noise=2.0, outliers=0.3, seed=9)
    start = (
        se3_exp(
            0.3
            * torch.randn(3, 6, generator=torch.Generator().manual_seed(10), dtype=torch.float64)
        )
        @ pose
    )
    prob = ReprojectionProblem(pts, pix, K.expand(3, 3, 3), torch.ones(3, 15), 5.0, 1e-4)
    outs = [
        lm_on_se3(
            start,
            prob.cost,
            lambda t: prob.derivatives(t, exact=False),
            depth_scale=torch.ones(3, dtype=torch.float64),
            max_iterations=60,
            xtol=1e-10,
            reuse_derivatives=r,
        )
        for r in (False, True)
    ]
    for x, y in zip(*outs, strict=False):
        assert torch.equal(x, y)
