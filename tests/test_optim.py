"""Fused Adam (mincd_bench.optim): the same update as the single-tensor Adam on fixed inputs."""

import torch

from mincd_bench.config import load_config
from mincd_bench.methods.base import MatrMethod
from mincd_bench.optim import adam


def _run(fused: bool, steps: int = 5) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    params = [
        torch.randn(shape, generator=g).requires_grad_() for shape in ((7, 3), (5,), (2, 4, 3))
    ]
    grads = [[torch.randn(p.shape, generator=g) for p in params] for _ in range(steps)]
    opt = adam(
        [{"params": params[:2], "lr": 1e-3}, {"params": params[2:], "lr": 3e-4}],
        lr=1e-3,
        weight_decay=1e-4,
        fused=fused,
    )
    assert opt.defaults["fused"] is (True if fused else None)
    for step in grads:
        for p, gr in zip(params, step, strict=False):
            p.grad = gr.clone()
        opt.step()
    return [p.detach() for p in params]


def test_fused_adam_matches_the_single_tensor_update():
    fused, plain, start = _run(True), _run(False), _run(False, steps=0)
    for a, b, s in zip(fused, plain, start, strict=False):
        assert (a - s).abs().min() > 1e-5  # every entry moved (5 steps of ~lr each)
        torch.testing.assert_close(a, b, rtol=0, atol=1e-7)  # float32 rounding of the same update


def test_training_configures_the_fused_adam():
    opt = MatrMethod(load_config("smoke")).configure_optimizers()["optimizer"]
    assert isinstance(opt, torch.optim.Adam) and opt.defaults["fused"] is True
