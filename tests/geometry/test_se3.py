"""SO(3) / SE(3) maps: round trips, Taylor branches, first and second derivatives at 0 and near
pi."""

import math

import pytest
import torch
from torch.autograd import gradcheck, gradgradcheck

from mincd_bench.geometry import se3

ANGLES = [0.0, 1e-9, 1e-4, 0.05, 0.2, 1.0, 1.5, 1.7, 3.0, math.pi - 1e-3, math.pi - 1e-7]


def _axes(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(n, 3, generator=g)
    return a / a.norm(dim=-1, keepdim=True)


def _rodrigues_reference(omega):
    theta = omega.norm(dim=-1, keepdim=True)[..., None]
    k = se3.hat(omega / omega.norm(dim=-1, keepdim=True).clamp_min(1e-300))
    return torch.eye(3) + torch.sin(theta) * k + (1 - torch.cos(theta)) * k @ k


@pytest.mark.parametrize("angle", ANGLES)
def test_so3_exp_log_round_trip(angle):
    omega = _axes(8) * angle
    rot = se3.so3_exp(omega)
    assert torch.allclose(rot @ rot.transpose(-1, -2), torch.eye(3).expand(8, 3, 3), atol=1e-14)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(8), atol=1e-14)
    if angle > 0:
        assert torch.allclose(rot, _rodrigues_reference(omega), atol=1e-14)
    back = se3.so3_log(rot)
    tol = 1e-6 if angle > math.pi - 1e-6 else 1e-12  # near pi the axis is ill-conditioned
    assert torch.allclose(back, omega, atol=tol)
    assert torch.allclose(se3.rotation_angle(rot), torch.full((8,), angle), atol=tol)


@pytest.mark.parametrize("angle", ANGLES[:-1])
def test_se3_exp_log_round_trip(angle):
    g = torch.Generator().manual_seed(1)
    xi = torch.cat([_axes(8) * angle, torch.randn(8, 3, generator=g)], dim=-1)
    t = se3.se3_exp(xi)
    assert torch.equal(t[:, 3], torch.tensor([0.0, 0, 0, 1]).expand(8, 4))
    assert torch.allclose(t[:, :3, :3], se3.so3_exp(xi[:, :3]), atol=1e-15)
    assert torch.allclose(se3.se3_log(t), xi, atol=1e-9 if angle > 3 else 1e-12)
    # se3_exp is the matrix exponential of the twist
    twist = torch.zeros(8, 4, 4)
    twist[:, :3, :3] = se3.hat(xi[:, :3])
    twist[:, :3, 3] = xi[:, 3:]
    assert torch.allclose(t, torch.linalg.matrix_exp(twist), atol=1e-12)


def test_taylor_branches_match_closed_forms():
    for theta in (0.09, 0.0999, 0.1001, 0.11):
        x = torch.tensor(theta * theta)
        t = torch.tensor(theta)
        exact = {
            "A": torch.sin(t) / t,
            "B": 2 * torch.sin(t / 2) ** 2 / t**2,
            "C": (t - torch.sin(t)) / t**3,
            "D": (1 - (t / 2) / torch.tan(t / 2)) / t**2,
        }
        for name, value in exact.items():
            assert abs(float(se3._coefficients(x, name) - value)) < 1e-12, (name, theta)


def _se3_exp_reference(xi):
    """The previous ``se3_exp`` (one ``_coefficients`` pass per coefficient), frozen."""
    omega, v = xi[..., :3], xi[..., 3:]
    theta2 = (omega * omega).sum(-1)
    a, b, c = (se3._coefficients(theta2, w)[..., None, None] for w in "ABC")
    w = se3.hat(omega)
    w2 = w @ w
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device)
    return se3._assemble(eye + a * w + b * w2, ((eye + b * w + c * w2) @ v[..., None])[..., 0])


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_se3_exp_with_shared_coefficients_is_bitwise_the_reference(dtype):
    angles = torch.tensor(ANGLES + [0.0999, 0.1, 0.1001, 10.0], dtype=torch.float64)
    g = torch.Generator().manual_seed(5)
    omega = _axes(len(angles), seed=5).double() * angles[:, None]
    xi = torch.cat([omega, torch.randn(len(angles), 3, generator=g, dtype=torch.float64)], -1).to(
        dtype
    )
    xi = torch.cat(
        [xi, torch.randn(3, 5, 6, generator=g, dtype=torch.float64).to(dtype).flatten(0, 1)]
    )
    assert torch.equal(se3.se3_exp(xi), _se3_exp_reference(xi))
    a, b = xi.clone().requires_grad_(), xi.clone().requires_grad_()
    weights = torch.randn(len(xi), 4, 4, generator=g, dtype=torch.float64).to(dtype)
    (se3.se3_exp(a) * weights).sum().backward()
    (_se3_exp_reference(b) * weights).sum().backward()
    eps = torch.finfo(dtype).eps
    torch.testing.assert_close(
        a.grad, b.grad, rtol=8 * eps, atol=8 * eps
    )  # the same terms, summed in another order


@pytest.mark.parametrize("angle", [0.0, 1e-6, 0.3, 2.0, math.pi - 1e-3])
def test_exp_first_and_second_derivatives(angle):
    omega = (_axes(2, seed=3) * angle).requires_grad_()
    assert gradcheck(se3.so3_exp, (omega,))
    assert gradgradcheck(se3.so3_exp, (omega,))
    g = torch.Generator().manual_seed(4)
    xi = torch.cat([omega.detach(), torch.randn(2, 3, generator=g)], -1).requires_grad_()
    assert gradcheck(se3.se3_exp, (xi,))
    assert gradgradcheck(se3.se3_exp, (xi,))


def test_exp_derivatives_exactly_at_zero_are_finite_and_correct():
    omega = torch.zeros(1, 3, requires_grad=True)
    rot = se3.so3_exp(omega)
    (jac,) = torch.autograd.grad(rot[0, 2, 1], omega, create_graph=True)
    assert torch.allclose(jac, torch.tensor([[1.0, 0, 0]]))  # d R / d omega at 0 = hat(e_k)
    (hess,) = torch.autograd.grad(jac.sum(), omega)
    assert torch.isfinite(hess).all()


@pytest.mark.parametrize("angle", [1e-6, 0.05, 0.3, 1.2, 2.0, 3.0, math.pi - 1e-3])
def test_log_first_and_second_derivatives(angle):
    rot = se3.so3_exp(_axes(2, seed=5) * angle).requires_grad_()
    assert gradcheck(se3.so3_log, (rot,))
    assert gradgradcheck(se3.so3_log, (rot,))
    g = torch.Generator().manual_seed(6)
    xi = torch.cat([_axes(2, seed=5) * angle, torch.randn(2, 3, generator=g)], -1)
    t = se3.se3_exp(xi).requires_grad_()
    assert gradcheck(se3.se3_log, (t,))


def test_log_at_identity_and_pi_is_finite():
    eye = torch.eye(3).expand(2, 3, 3).clone().requires_grad_()
    out = se3.so3_log(eye)
    assert torch.equal(out.detach(), torch.zeros(2, 3))
    (grad,) = torch.autograd.grad(out.sum(), eye)
    assert torch.isfinite(grad).all()
    flip = torch.diag(torch.tensor([1.0, -1.0, -1.0]))[None].requires_grad_()  # pi about x
    omega = se3.so3_log(flip)
    assert torch.allclose(omega.detach().abs(), torch.tensor([[math.pi, 0, 0]]))
    (grad,) = torch.autograd.grad(omega.sum(), flip)
    assert torch.isfinite(grad).all()


def test_rotvec_translation_round_trip_and_float32():
    g = torch.Generator().manual_seed(7)
    params = torch.cat([_axes(4) * 0.7, torch.randn(4, 3, generator=g)], -1)
    t = se3.rotvec_translation_to_transform(params)
    assert torch.allclose(t[:, :3, 3], params[:, 3:])
    assert torch.allclose(
        torch.cat([se3.so3_log(t[:, :3, :3]), t[:, :3, 3]], -1), params, atol=1e-12
    )
    p32 = params.float()
    t32 = se3.rotvec_translation_to_transform(p32)
    assert t32.dtype == torch.float32
    assert torch.allclose(se3.so3_log(se3.so3_exp(p32[:, :3])), p32[:, :3], atol=1e-5)
    assert torch.allclose(
        se3.hat(params[:, :3]) @ params[:, 3:, None],
        torch.linalg.cross(params[:, :3], params[:, 3:])[..., None],
    )
    assert torch.allclose(se3.vee(se3.hat(params[:, :3])), params[:, :3])
