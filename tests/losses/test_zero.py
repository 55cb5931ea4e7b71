"""The zero attached to the graph: the former ``x.sum() * 0`` idiom, value (sign included) and
gradient."""

import torch

from mincd_bench.losses.zero import attached_zero


def _bits(t):
    return t.detach().reshape(-1).clone().view(torch.uint8)


def test_equals_the_former_idiom_value_sign_and_gradient():
    g = torch.Generator().manual_seed(0)
    a = (torch.randn(4, 3, generator=g) - 5).requires_grad_()  # negative sum: the idiom gives -0.0
    b = torch.randn(6, generator=g).abs().requires_grad_()
    for new, old in (
        (lambda: attached_zero(a), lambda: a.sum() * 0),
        (lambda: attached_zero(a, b), lambda: a.sum() * 0 + b.sum() * 0),
        (lambda: attached_zero(a, dim=-1), lambda: a.sum(-1) * 0),
    ):
        got, want = new(), old()
        assert (
            got.shape == want.shape and torch.equal(_bits(got), _bits(want)) and got.requires_grad
        )
        weights = torch.arange(1.0, got.numel() + 1).reshape(got.shape)
        grads = torch.autograd.grad((got * weights).sum(), (a, b), allow_unused=True)
        former = torch.autograd.grad((want * weights).sum(), (a, b), allow_unused=True)
        for x, y in zip(grads, former, strict=False):
            assert (x is None and y is None) or torch.equal(x, y)
    assert attached_zero(a).item() == 0.0 and torch.equal(
        torch.autograd.grad(attached_zero(a, b), a)[0], torch.zeros(4, 3)
    )
