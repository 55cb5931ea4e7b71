"""Fused Adam (mincd_bench.optim): the same update as the single-tensor Adam on fixed inputs, and
the flat-buffer Adam the same as the per-tensor fused one."""

import copy

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.methods.base import MatrMethod
from mincd_bench.optim import FlatAdam, adam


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
    assert isinstance(opt, FlatAdam) and opt.defaults["fused"] is True


def _model(seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.Tanh(), torch.nn.Linear(7, 3))


def _train(model, opt, steps: int, start: int = 0) -> None:
    g = torch.Generator().manual_seed(1)
    xs = [torch.randn(4, 5, generator=g) for _ in range(start + steps)]
    for x in xs[start:]:
        opt.zero_grad()
        model(x).pow(2).sum().backward()
        opt.step()


def _groups(model):
    return [
        {"params": list(model[0].parameters()), "lr": 1e-2},
        {"params": list(model[2].parameters()), "lr": 3e-3},
    ]


def test_flat_adam_steps_every_entry_as_the_per_tensor_fused_adam():
    flat_model, ref_model = _model(), _model()
    flat = adam(_groups(flat_model), lr=1e-2, weight_decay=1e-4)
    ref = adam(_groups(ref_model), lr=1e-2, weight_decay=1e-4, flat=False)
    assert isinstance(flat, FlatAdam) and not isinstance(ref, FlatAdam)
    assert [len(g["params"]) for g in flat.param_groups] == [1, 1]  # one buffer per group
    start = [p.detach().clone() for p in ref_model.parameters()]
    _train(flat_model, flat, 6)
    _train(ref_model, ref, 6)
    for a, b, s in zip(flat_model.parameters(), ref_model.parameters(), start, strict=True):
        assert (b - s).abs().min() > 1e-4  # every entry moved
        assert torch.equal(a, b)  # elementwise: the same rounding entry by entry
    # the parameters are views of the buffers, the gradients views of the gradient buffers
    buffer = flat.param_groups[1]["params"][0]
    assert torch.equal(buffer, torch.cat([p.reshape(-1) for p in flat_model[2].parameters()]))
    assert flat_model[2].weight.data_ptr() == buffer.data_ptr()
    assert flat_model[2].bias.grad.data_ptr() == buffer.grad.data_ptr() + 7 * 3 * 4


def test_flat_adam_resumes_from_a_per_tensor_adam_state():
    ref_model, resumed_model = _model(), _model()
    ref = adam(_groups(ref_model), lr=1e-2, flat=False)
    _train(ref_model, ref, 3)
    saved = {k: v.detach().clone() for k, v in ref_model.state_dict().items()}
    saved_opt = copy.deepcopy(ref.state_dict())
    _train(ref_model, ref, 3, start=3)  # the per-tensor Adam goes on

    resumed_model.load_state_dict(saved)
    flat = adam(_groups(resumed_model), lr=1e-2)
    flat.load_state_dict(saved_opt)
    assert float(flat.state[flat.param_groups[0]["params"][0]]["step"]) == 3.0
    _train(resumed_model, flat, 3, start=3)
    for a, b in zip(resumed_model.parameters(), ref_model.parameters(), strict=True):
        assert torch.equal(a, b)
    # and its own state round-trips
    again_model = _model()
    again_model.load_state_dict(resumed_model.state_dict())
    again = adam(_groups(again_model), lr=1e-2)
    again.load_state_dict(copy.deepcopy(flat.state_dict()))  # a checkpoint: not shared
    _train(again_model, again, 2, start=6)
    _train(resumed_model, flat, 2, start=6)
    for a, b in zip(again_model.parameters(), resumed_model.parameters(), strict=True):
        assert torch.equal(a, b)


def test_flat_adam_refuses_a_per_tensor_state_at_different_steps():
    model = _model()
    ref = adam(_groups(model), lr=1e-2, flat=False)
    _train(model, ref, 2)
    state = copy.deepcopy(ref.state_dict())
    first = state["param_groups"][0]["params"][0]
    state["state"][first]["step"] = torch.tensor(1.0)
    flat = adam(_groups(_model()), lr=1e-2)
    with pytest.raises(ValueError, match=r"different step counts \[1\.0, 2\.0\]"):
        flat.load_state_dict(state)


def test_flat_adam_takes_a_gradient_set_by_hand_and_none_as_zero():
    flat_model, ref_model = _model(), _model()
    flat = adam(_groups(flat_model), lr=1e-2)
    ref = adam(_groups(ref_model), lr=1e-2, flat=False)
    g = torch.Generator().manual_seed(2)
    grads = [torch.randn(p.shape, generator=g) for p in ref_model.parameters()]
    for model in (flat_model, ref_model):
        for p, gr in zip(model.parameters(), grads, strict=True):
            p.grad = gr.clone()
    flat_model[2].bias.grad = None  # the flat Adam steps it with a zero gradient
    ref_model[2].bias.grad.zero_()
    flat.step()
    ref.step()
    for a, b in zip(flat_model.parameters(), ref_model.parameters(), strict=True):
        assert torch.equal(a, b)
    buffer = flat.param_groups[1]["params"][0]
    assert flat_model[2].weight.grad.data_ptr() == buffer.grad.data_ptr()  # re-bound to the view
    assert torch.equal(flat_model[2].weight.grad, grads[2])
    assert torch.equal(flat_model[2].bias.grad, torch.zeros(3))


def test_flat_adam_refuses_a_parameter_moved_after_it_was_built():
    model = _model()
    flat = adam(_groups(model), lr=1e-2)
    model[0].weight.data = model[0].weight.data.clone()
    with pytest.raises(RuntimeError, match="storage was replaced after the optimiser was built"):
        flat.step()


def test_flat_adam_leaves_parameters_alone_on_a_device_without_the_fused_kernel():
    params = [torch.nn.Parameter(torch.zeros(3, device="meta"))]  # meta: no fused Adam kernel
    assert FlatAdam.can_flatten(params) is False
    assert FlatAdam.can_flatten([torch.nn.Parameter(torch.zeros(3))]) is True
