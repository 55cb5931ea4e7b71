"""Log-domain Sinkhorn: marginals, padding masks, dustbin, gradients."""

import pytest
import torch
from torch.autograd import gradcheck

from mincd_bench.errors import InputError
from mincd_bench.geometry.sinkhorn import log_sinkhorn, sinkhorn


def _scores(b, m, n, seed=0):
    return torch.randn(b, m, n, generator=torch.Generator().manual_seed(seed))


def test_uniform_marginals_and_reference_scaling():
    s = _scores(2, 5, 7)
    plan = sinkhorn(s, iterations=500, temperature=0.5)
    assert torch.allclose(plan.sum(2), torch.full((2, 5), 1 / 5), atol=1e-10)
    assert torch.allclose(plan.sum(1), torch.full((2, 7), 1 / 7), atol=1e-10)
    # the plan is diag(a) exp(S / eps) diag(b): plain (non-log) Sinkhorn gives the same matrix
    k = torch.exp(s / 0.5)
    u = torch.ones(2, 5)
    for _ in range(500):
        v = (1 / 7) / (k.transpose(1, 2) @ u[..., None])[..., 0]
        u = (1 / 5) / (k @ v[..., None])[..., 0]
    assert torch.allclose(plan, u[..., None] * k * v[:, None], atol=1e-12)


def test_explicit_marginals_and_low_temperature_is_stable():
    mu = torch.tensor([[0.1, 0.2, 0.3, 0.4]])
    nu = torch.tensor([[0.25, 0.25, 0.25, 0.25]])
    plan = sinkhorn(_scores(1, 4, 4), mu, nu, iterations=300, temperature=0.2)
    assert torch.allclose(plan.sum(2), mu, atol=1e-10)
    assert torch.allclose(plan.sum(1), nu, atol=1e-10)
    # exp(S / eps) ~ exp(5000) overflows in the plain domain; the log domain stays finite and the
    # last (column) update still meets its marginals exactly
    plan = sinkhorn(_scores(1, 4, 4) * 50, mu, nu, iterations=50, temperature=0.01)
    assert torch.isfinite(plan).all()
    assert torch.allclose(plan.sum(1), nu, atol=1e-12)


def test_padding_masks_give_exact_zeros_and_match_the_unpadded_problem():
    s = _scores(1, 6, 8)
    row_mask = torch.tensor([[True] * 4 + [False] * 2])
    col_mask = torch.tensor([[True] * 5 + [False] * 3])
    log_p = log_sinkhorn(s, iterations=200, row_mask=row_mask, col_mask=col_mask)
    assert torch.isinf(log_p[0, 4:]).all() and torch.isinf(log_p[0, :, 5:]).all()
    ref = log_sinkhorn(s[:, :4, :5], iterations=200)
    assert torch.allclose(log_p[:, :4, :5], ref, atol=1e-12)
    # zero marginals act like a mask (BPnPNet's zero prior for replicated points)
    mu = torch.tensor([[0.25] * 4 + [0.0] * 2])
    nu = torch.tensor([[0.2] * 5 + [0.0] * 3])
    assert torch.allclose(sinkhorn(s, mu, nu, iterations=200), log_p.exp(), atol=1e-12)
    # gradients stay finite through masked entries
    s = s.clone().requires_grad_()
    log_sinkhorn(s, iterations=20, row_mask=row_mask, col_mask=col_mask).exp().sum().backward()
    assert torch.isfinite(s.grad).all()
    assert torch.equal(s.grad[0, 4:], torch.zeros(2, 8))


def test_dustbin_marginals():
    s = _scores(2, 3, 5)
    plan = sinkhorn(s, iterations=500, dustbin=0.5)
    assert plan.shape == (2, 4, 6)
    norm = 3 + 5
    assert torch.allclose(plan.sum(2), torch.tensor([1, 1, 1, 5.0]).expand(2, 4) / norm, atol=1e-9)
    assert torch.allclose(
        plan.sum(1), torch.tensor([1, 1, 1, 1, 1, 3.0]).expand(2, 6) / norm, atol=1e-9
    )
    # a very low dustbin score pushes all mass into the real block
    plan_low = sinkhorn(s, iterations=500, dustbin=-50.0)
    assert plan_low[:, :3, :5].sum() > plan[:, :3, :5].sum()


def test_gradcheck_scores_dustbin_and_marginals():
    s = _scores(1, 3, 4).requires_grad_()
    alpha = torch.tensor(0.3, requires_grad=True)
    assert gradcheck(
        lambda s, a: log_sinkhorn(s, iterations=15, temperature=0.7, dustbin=a), (s, alpha)
    )
    mu = torch.tensor([[0.2, 0.3, 0.5]], requires_grad=True)
    nu = torch.tensor([[0.1, 0.2, 0.3, 0.4]], requires_grad=True)
    # perturbing mu alone breaks the balance check, so normalise inside
    assert gradcheck(
        lambda s, a, b: sinkhorn(s, a / a.sum(), b / b.sum(), iterations=15), (s, mu, nu)
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(scores=torch.zeros(3, 4)), "(B, M, N)"),
        (dict(scores=torch.full((1, 2, 2), float("nan"))), "NaN"),
        (dict(scores=torch.zeros(1, 2, 2), temperature=0.0), "temperature"),
        (
            dict(scores=torch.zeros(1, 2, 2), row_mask=torch.ones(1, 3, dtype=torch.bool)),
            "row_mask",
        ),
        (
            dict(
                scores=torch.zeros(1, 2, 2),
                row_marginals=torch.tensor([[0.5, 0.5]]),
                col_marginals=torch.tensor([[0.9, 0.9]]),
            ),
            "same total",
        ),
        (
            dict(
                scores=torch.zeros(1, 2, 2),
                row_marginals=torch.tensor([[-0.5, 1.5]]),
                col_marginals=torch.tensor([[0.5, 0.5]]),
            ),
            "non-negative",
        ),
    ],
)
def test_bad_input(kwargs, message):
    with pytest.raises(
        InputError, match="sinkhorn.*" + message.replace("(", r"\(").replace(")", r"\)")
    ):
        log_sinkhorn(**kwargs)


@pytest.mark.parametrize(
    "extra", [dict(), dict(dustbin=0.3), dict(row_mask=torch.tensor([[True] * 5 + [False] * 2]))]
)
def test_checkpointed_backward_equals_the_unrolled_gradient(extra):
    """Issue 12 item 6: recomputing each iteration in the backward gives the plain unrolled
    gradient."""
    s = _scores(1, 7, 6).double().requires_grad_()
    w = torch.randn(
        1,
        7 + ("dustbin" in extra),
        6 + ("dustbin" in extra),
        generator=torch.Generator().manual_seed(1),
        dtype=torch.float64,
    )
    grads, plans = [], []
    for checkpoint in (False, True):
        log_p = log_sinkhorn(s, iterations=100, temperature=0.1, checkpoint=checkpoint, **extra)
        (w * log_p.exp()).sum().backward()
        grads.append(s.grad.clone())
        plans.append(log_p.detach())
        s.grad = None
    assert torch.equal(plans[0], plans[1])
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-12, atol=1e-15)
    assert grads[0].abs().max() > 1e-3
    assert gradcheck(
        lambda x: log_sinkhorn(x, iterations=10, temperature=0.7, checkpoint=True), (s,)
    )


@pytest.mark.parametrize(
    "extra",
    [
        dict(),
        dict(dustbin=0.3),
        dict(row_mask=torch.tensor([[True] * 5 + [False] * 2])),
        dict(col_mask=torch.tensor([[True] * 4 + [False] * 2])),
    ],
)
def test_fused_backward_equals_the_unrolled_gradient(extra):
    """Issue 12 item 2: the hand-written reverse pass gives the plain unrolled plan (bit for bit)
    and its gradient (to rounding), as the checkpointed one did."""
    s = _scores(1, 7, 6).double().requires_grad_()
    w = torch.randn(
        1,
        7 + ("dustbin" in extra),
        6 + ("dustbin" in extra),
        generator=torch.Generator().manual_seed(1),
        dtype=torch.float64,
    )
    grads, plans = [], []
    for backward in ("autograd", "checkpoint", "fused"):
        log_p = log_sinkhorn(s, iterations=100, temperature=0.1, backward=backward, **extra)
        (w * log_p.exp()).sum().backward()
        grads.append(s.grad.clone())
        plans.append(log_p.detach())
        s.grad = None
    assert torch.equal(plans[0], plans[2]) and torch.equal(plans[1], plans[2])
    torch.testing.assert_close(grads[2], grads[0], rtol=1e-12, atol=1e-15)
    assert grads[0].abs().max() > 1e-3


def test_fused_backward_gradcheck_scores_dustbin_and_marginals():
    s = _scores(1, 3, 4).requires_grad_()
    alpha = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)
    assert gradcheck(
        lambda s, a: log_sinkhorn(s, iterations=15, temperature=0.7, dustbin=a, backward="fused"),
        (s, alpha),
    )
    mu = torch.tensor([[0.2, 0.3, 0.5]], dtype=torch.float64, requires_grad=True)
    nu = torch.tensor([[0.1, 0.2, 0.3, 0.4]], dtype=torch.float64, requires_grad=True)
    assert gradcheck(
        lambda s, a, b: sinkhorn(s, a / a.sum(), b / b.sum(), iterations=15, backward="fused"),
        (s, mu, nu),
    )
    # explicit marginals in float32 without grad on the scores: only the marginals get one
    s32 = _scores(1, 3, 4).float()
    mu32 = torch.tensor([[0.2, 0.3, 0.5]], requires_grad=True)
    sinkhorn(s32, mu32, torch.full((1, 4), 0.25), iterations=20, backward="fused").sum().backward()
    assert mu32.grad is not None and torch.isfinite(mu32.grad).all()
    with pytest.raises(InputError, match="backward must be one of"):
        log_sinkhorn(s, backward="implicit")
