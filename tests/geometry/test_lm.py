"""The shared PnP machinery: the implicit Newton step's Hessian fallbacks."""

import torch

from mincd_bench.geometry.lm import PnPStatus, implicit_newton_step
from mincd_bench.geometry.se3 import so3_log


def test_hessian_fallbacks():
    pose = torch.eye(4).repeat(3, 1, 1)
    status = torch.zeros(3, dtype=torch.long)
    x = torch.ones(3, 6, requires_grad=True)
    hess = torch.eye(6).repeat(3, 1, 1)
    hess[1, 0, 0] = 0  # PSD but singular: damped Cholesky
    hess[2, 0, 0] = -1  # indefinite: zero gradient
    out, new_status = implicit_newton_step(pose, status, 2 * x, hess)
    assert new_status.tolist() == [PnPStatus.OK, PnPStatus.HESSIAN_DAMPED, PnPStatus.HESSIAN_NOT_PD]
    assert torch.equal(out.detach(), pose)
    (grad,) = torch.autograd.grad(so3_log(out[:, :3, :3]).sum() + out[:, :3, 3].sum(), x)
    assert (
        torch.allclose(grad[0], -2 * torch.ones(6))
        and torch.isfinite(grad[1]).all()
        and grad[1].abs().max() > 1e6
    )
    assert torch.equal(grad[2], torch.zeros(6))
