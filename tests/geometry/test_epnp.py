"""The +Diff. PnP layer (weighted EPnP + LM): exact recovery, robustness, implicit gradients, bad
input."""

import cv2
import pytest
import torch
from torch.autograd import gradcheck

from mincd_bench.errors import InputError
from mincd_bench.geometry.epnp import solve_pnp, weighted_epnp
from mincd_bench.geometry.lm import PnPStatus
from mincd_bench.geometry.reprojection import reprojection_derivatives, reprojection_residuals
from mincd_bench.geometry.se3 import se3_exp

from .pnp_problems import K, pose_errors, random_problems


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("n", [4, 5, 7, 60])
def test_noise_free_recovery(planar, n):
    points, pixels, pose, _ = random_problems(16, n, planar=planar, seed=n)
    weights = 0.2 + torch.rand(16, n, generator=torch.Generator().manual_seed(1))
    res = solve_pnp(points, pixels, K, weights)
    rot, trans = pose_errors(res.cloud_to_camera, pose)
    assert res.converged.all() and (res.status == PnPStatus.OK).all()
    assert rot.max() < 1e-9 and trans.max() < 1e-9
    closed, found = weighted_epnp(points, pixels, K, weights)
    rot, trans = pose_errors(closed, pose)
    assert found.all() and rot.max() < 1e-7 and trans.max() < 1e-7


def test_zero_weights_ignore_outliers_and_points_behind_the_camera():
    points, pixels, pose, _ = random_problems(8, 30, seed=2)
    weights = torch.ones(8, 30)
    # 10 gross outliers with zero weight, three of them behind the camera
    pixels[:, :10] = torch.rand(8, 10, 2, generator=torch.Generator().manual_seed(3)) * 600
    cam = points[:, :3] @ pose[:, :3, :3].transpose(1, 2) + pose[:, None, :3, 3]
    cam[..., 2] = -cam[..., 2]
    points[:, :3] = (cam - pose[:, None, :3, 3]) @ pose[:, :3, :3]
    weights[:, :10] = 0
    res = solve_pnp(points, pixels, K, weights)
    rot, trans = pose_errors(res.cloud_to_camera, pose)
    assert res.converged.all() and rot.max() < 1e-9 and trans.max() < 1e-9


def test_weighted_points_behind_the_camera_stay_finite_and_robust():
    points, pixels, pose, _ = random_problems(4, 40, noise=0.5, seed=4)
    cam = points @ pose[:, :3, :3].transpose(1, 2) + pose[:, None, :3, 3]
    cam[:, :4, 2] = -cam[:, :4, 2]  # four matched points end up behind the camera
    points = (cam - pose[:, None, :3, 3]) @ pose[:, :3, :3]
    pts = points.clone().requires_grad_()
    res = solve_pnp(pts, pixels, K, huber=3.0)
    res.cloud_to_camera.sum().backward()
    rot, trans = pose_errors(res.cloud_to_camera.detach(), pose)
    assert torch.isfinite(res.cloud_to_camera).all() and torch.isfinite(pts.grad).all()
    assert res.converged.all() and rot.max() < 0.02 and trans.max() < 0.05
    assert (
        reprojection_residuals(pose, points, pixels, K)[:, :4].norm(dim=-1) > 5
    ).all()  # true outliers


def test_no_worse_than_opencv_iterative_on_clean_data():
    points, pixels, pose, _ = random_problems(40, 50, noise=1.0, seed=5)
    ours = pose_errors(solve_pnp(points, pixels, K).cloud_to_camera, pose)
    cv = []
    for i in range(40):
        _, rvec, tvec = cv2.solvePnP(
            points[i].numpy(), pixels[i].numpy(), K.numpy(), None, flags=cv2.SOLVEPNP_ITERATIVE
        )
        t = torch.eye(4)
        t[:3, :3] = torch.from_numpy(cv2.Rodrigues(rvec)[0])
        t[:3, 3] = torch.from_numpy(tvec[:, 0])
        cv.append(t)
    theirs = pose_errors(torch.stack(cv), pose)
    # same least-squares optimum: per-problem agreement, and medians no worse
    assert ours[0].median() <= theirs[0].median() * 1.001 + 1e-12
    assert ours[1].median() <= theirs[1].median() * 1.001 + 1e-12


def test_huber_handles_outliers():
    points, pixels, pose, _ = random_problems(30, 100, noise=1.0, outliers=0.2, seed=6)
    plain = pose_errors(solve_pnp(points, pixels, K).cloud_to_camera, pose)
    res = solve_pnp(points, pixels, K, huber=2.0)
    robust = pose_errors(res.cloud_to_camera, pose)
    assert res.converged.all()
    assert robust[0].median() < 2e-3 and robust[0].median() < 0.1 * plain[0].median()


def _small_problem(seed=10):
    points, pixels, _, _ = random_problems(2, 7, noise=2.0, seed=seed)
    weights = 0.5 + torch.rand(2, 7, generator=torch.Generator().manual_seed(seed))
    return points, pixels, weights


@pytest.mark.parametrize("huber", [None, 3.0])
def test_gradcheck_points_pixels_weights(huber):
    points, pixels, weights = _small_problem()

    def layer(p, u, w):
        return solve_pnp(
            p, u, K, w, huber=huber, xtol=1e-13, robust_init_iterations=0
        ).cloud_to_camera

    inputs = tuple(t.clone().requires_grad_() for t in (points, pixels, weights))
    assert gradcheck(layer, inputs, eps=1e-6, atol=1e-6, rtol=1e-5)


def test_gradcheck_intrinsics():
    points, pixels, weights = _small_problem(seed=11)

    def layer(f, c):
        k = torch.stack(
            [torch.stack([f[0], f[0] * 0, c[0]]), torch.stack([f[0] * 0, f[1], c[1]]), K[2]]
        )
        return solve_pnp(points, pixels, k, weights, xtol=1e-13).cloud_to_camera

    f = torch.tensor([585.0, 585.0], requires_grad=True)
    c = torch.tensor([320.0, 240.0], requires_grad=True)
    assert gradcheck(layer, (f, c), eps=1e-5, atol=1e-7, rtol=1e-5)


def test_implicit_gradient_matches_autograd_through_a_long_unrolled_lm():
    points, pixels, pose, _ = random_problems(1, 10, noise=2.0, seed=12)
    weights = (
        0.5 + torch.rand(1, 10, generator=torch.Generator().manual_seed(13))
    ).requires_grad_()
    pts = points.clone().requires_grad_()
    target = torch.randn(4, 4, generator=torch.Generator().manual_seed(14))

    res = solve_pnp(pts, pixels, K, weights, xtol=1e-13)
    implicit = torch.autograd.grad((res.cloud_to_camera * target).sum(), (pts, weights))

    # 40 Gauss-Newton steps from a perturbed start, every step on the autograd graph
    t = se3_exp(0.05 * torch.ones(1, 6)) @ res.cloud_to_camera.detach()
    for _ in range(40):
        g, h = reprojection_derivatives(t, pts, pixels, K, weights, exact=False)
        t = se3_exp(-torch.linalg.solve(h, g)) @ t
    assert torch.allclose(t, res.cloud_to_camera, atol=1e-10)
    unrolled = torch.autograd.grad((t * target).sum(), (pts, weights))
    for a, b in zip(implicit, unrolled, strict=False):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-9 * b.abs().max().item())


def test_per_sample_failures_are_flagged_never_nan():
    points, pixels, pose, _ = random_problems(4, 8, seed=15)
    weights = torch.ones(4, 8)
    weights[1, 3:] = 0  # three points left: too few
    points[2] = torch.linspace(0, 1, 8)[:, None] * torch.tensor([1.0, 2.0, 3.0])  # collinear
    pts = points.clone().requires_grad_()
    w = weights.clone().requires_grad_()
    res = solve_pnp(pts, pixels, K, w)
    assert res.status.tolist() == [
        PnPStatus.OK,
        PnPStatus.TOO_FEW_POINTS,
        PnPStatus.DEGENERATE,
        PnPStatus.OK,
    ]
    assert res.converged.tolist() == [True, False, False, True]
    assert torch.equal(res.cloud_to_camera[1].detach(), torch.eye(4)) and torch.equal(
        res.cloud_to_camera[2].detach(), torch.eye(4)
    )
    assert torch.isinf(res.cost[1]) and torch.isinf(res.cost[2])
    res.cloud_to_camera.sum().backward()
    assert torch.isfinite(pts.grad).all() and torch.isfinite(w.grad).all()
    assert torch.equal(pts.grad[1:3], torch.zeros(2, 8, 3)) and pts.grad[0].abs().sum() > 0
    rot, trans = pose_errors(res.cloud_to_camera.detach()[[0, 3]], pose[[0, 3]])
    assert rot.max() < 1e-9


def test_not_converged_gives_zero_gradient():
    points, pixels, weights = _small_problem(seed=16)
    pts = points.clone().requires_grad_()
    start = se3_exp(0.1 * torch.ones(2, 6)) @ solve_pnp(points, pixels, K, weights).cloud_to_camera
    res = solve_pnp(pts, pixels, K, weights, init=start, max_iterations=1)
    assert (res.status == PnPStatus.MAX_ITERATIONS).all() and not res.converged.any()
    res.cloud_to_camera.sum().backward()
    assert torch.equal(pts.grad, torch.zeros_like(pts))


def test_float32_in_float32_out_with_batched_intrinsics():
    points, pixels, pose, _ = random_problems(3, 20, noise=0.5, seed=17)
    k = K.expand(3, 3, 3).clone()
    pts = points.float().requires_grad_()
    res = solve_pnp(pts, pixels.float(), k.float())
    assert res.cloud_to_camera.dtype == torch.float32 and res.cost.dtype == torch.float32
    res.cloud_to_camera.sum().backward()
    assert pts.grad.dtype == torch.float32 and torch.isfinite(pts.grad).all()
    ref = solve_pnp(points, pixels, k).cloud_to_camera
    assert torch.allclose(res.cloud_to_camera.double(), ref, atol=1e-5)


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize(
    "n, outliers, huber", [(4, 0.0, None), (7, 0.0, None), (60, 0.2, 2.0), (300, 0.0, None)]
)
def test_batched_epnp_start_is_the_per_candidate_one(planar, n, outliers, huber, monkeypatch):
    """The five beta subsets in one solve and one Gauss-Newton, the candidates in one absolute
    orientation: the same start as one of each per candidate (tests/geometry/epnp_reference.py),
    and the same solve_pnp result from it."""
    import mincd_bench.geometry.epnp as epnp
    from mincd_bench.geometry.reprojection import ReprojectionProblem

    from .epnp_reference import _epnp_best as reference

    points, pixels, _, _ = random_problems(
        16, n, noise=1.0, outliers=outliers, planar=planar, seed=30 + n
    )
    weights = torch.rand(16, n, generator=torch.Generator().manual_seed(31), dtype=torch.float64)
    weights[0, 2:] = 0  # two positive weights (collinear): no start found
    prob = ReprojectionProblem(points, pixels, K.expand(16, 3, 3), weights, huber, 1e-4)
    (pose, cost, found), (ref_pose, ref_cost, ref_found) = epnp._epnp_best(prob), reference(prob)
    assert torch.equal(found, ref_found) and not found[0] and found[1:].all()
    # float rounding of the same solves; the beta Gauss-Newton's accept tests can turn it into a
    # difference of one of its last (tiny) steps
    torch.testing.assert_close(pose, ref_pose, rtol=0, atol=1e-8)
    torch.testing.assert_close(cost, ref_cost, rtol=1e-6, atol=0)
    weights[0] = 1
    got = solve_pnp(points, pixels, K, weights, huber=huber)
    monkeypatch.setattr(epnp, "_epnp_best", reference)
    ref = solve_pnp(points, pixels, K, weights, huber=huber)
    assert torch.equal(got.status, ref.status)
    # LM stops once its step is below xtol (1e-10): starts that differ by rounding end that close
    torch.testing.assert_close(got.cloud_to_camera, ref.cloud_to_camera, rtol=0, atol=1e-10)
    torch.testing.assert_close(got.cost, ref.cost, rtol=1e-12, atol=0)


def _bad(**over):
    points, pixels, _, _ = random_problems(2, 6, seed=19)
    args = dict(points=points, pixels=pixels, intrinsics=K, weights=torch.ones(2, 6))
    args.update(over)
    return args


@pytest.mark.parametrize(
    "over, message",
    [
        (dict(points=torch.zeros(2, 6, 2)), r"points must be \(B, N, 3\)"),
        (dict(pixels=torch.zeros(2, 5, 2)), "pixels must be"),
        (dict(weights=torch.ones(2, 5)), "weights must be"),
        (dict(intrinsics=torch.eye(4)), "intrinsics must be"),
        (
            dict(
                points=torch.zeros(2, 3, 3), pixels=torch.zeros(2, 3, 2), weights=torch.ones(2, 3)
            ),
            "at least 4 correspondences",
        ),
        (dict(points=torch.full((2, 6, 3), float("nan"))), "points contain NaN"),
        (dict(pixels=torch.full((2, 6, 2), float("inf"))), "pixels contain NaN"),
        (dict(weights=torch.full((2, 6), float("nan"))), "weights contain NaN"),
        (dict(weights=-torch.ones(2, 6)), "non-negative"),
        (dict(intrinsics=torch.diag(torch.tensor([-585.0, 585.0, 1.0]))), "fx > 0"),
        (dict(intrinsics=torch.diag(torch.tensor([585.0, 0.0, 1.0]))), "fx > 0"),
        (dict(intrinsics=torch.diag(torch.tensor([585.0, 585.0, 2.0]))), "last row"),
    ],
)
def test_bad_input(over, message):
    with pytest.raises(InputError, match="epnp.solve_pnp.*" + message):
        solve_pnp(**_bad(**over))


def test_bad_options():
    with pytest.raises(InputError, match="huber"):
        solve_pnp(**_bad(), huber=0.0)
    with pytest.raises(InputError, match="init"):
        solve_pnp(**_bad(), init=torch.eye(4))
