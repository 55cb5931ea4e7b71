"""The optimiser every training and step benchmark uses: Adam with PyTorch's fused kernel, over one
flat buffer per parameter group.

The fused kernel updates all the tensors of a parameter group in one call, where the default
single-tensor Adam on the CPU makes about ten calls per tensor (about 3,800 ATen calls per MATR step
at the cpu profile); the update is the same to float rounding (``tests/test_optim.py``). It is used
where every parameter's device has the kernel (CPU, CUDA, ...), the single-tensor Adam elsewhere.

On the CPU the fused kernel still makes seven ATen calls per tensor (the step counter's increment,
copy and ``item``), about 2,600 per MATR step at the cpu profile. :class:`FlatAdam` removes them:
the parameters of each group become views of one contiguous buffer, their gradients views of
another, and Adam steps the two buffers (seven calls per group). Adam is elementwise, so the update
of every entry is the one the per-tensor kernel makes. What differs:

- ``zero_grad`` zeroes the gradient buffer instead of setting gradients to None, so a parameter
  that got no gradient in a step steps with a zero gradient (its moments decay), where the
  per-tensor Adam skips it. Every parameter of the methods here gets a gradient in every step.
- A gradient that other code replaced (``p.grad = ...``, ``module.zero_grad()``) is copied back
  into the buffer before the step (None as zero), so the step never misses it.
- A parameter whose storage was replaced after the optimiser was built (``module.to(...)``, a
  ``p.data = ...``) is refused at the next step: move the module first.
- ``load_state_dict`` also takes the state of a per-tensor Adam over the same parameters (an older
  checkpoint) and concatenates it, when every tensor's step count is the same.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


def adam(
    params: Iterable,
    lr: float,
    weight_decay: float = 0.0,
    fused: bool = True,
    flat: bool = True,
) -> torch.optim.Adam:
    """Adam with the fused kernel (``fused``), over flat buffers (``flat``: :class:`FlatAdam`, only
    with the fused kernel); unfused where the fused kernel does not exist for the parameters'
    device (or ``fused=False``)."""
    params = list(params)
    if fused:
        try:
            if flat and FlatAdam.can_flatten(params):
                return FlatAdam(params, lr=lr, weight_decay=weight_decay)
            return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)
        except RuntimeError:  # a device without the fused kernel
            pass
    return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)


def _groups(params: list) -> list[dict]:
    """``params`` as a list of parameter groups (dicts), the way ``torch.optim`` reads them."""
    if params and isinstance(params[0], dict):
        return [dict(g, params=list(g["params"])) for g in params]
    return [{"params": params}]


class FlatAdam(torch.optim.Adam):
    """Fused Adam over one flat parameter buffer and one flat gradient buffer per group (module
    docstring). ``param_groups`` hold the flat buffers; ``views[i]`` the original parameters of
    group ``i``, in order."""

    @staticmethod
    def can_flatten(params: list) -> bool:
        """Whether every group's tensors are dense, contiguous, of one dtype and device that has
        the fused kernel, and need gradients (else nothing is rebound and the per-tensor Adam is
        used)."""
        from torch.utils._foreach_utils import _get_fused_kernels_supported_devices

        fused_devices = _get_fused_kernels_supported_devices()
        for group in _groups(params):
            ps = group["params"]
            if not ps or not all(isinstance(p, torch.Tensor) for p in ps):
                return False
            first = ps[0]
            if first.device.type not in fused_devices or not all(
                p.requires_grad
                and p.layout == torch.strided
                and p.is_contiguous()
                and p.dtype == first.dtype
                and p.device == first.device
                for p in ps
            ):
                return False
        return True

    def __init__(self, params: Iterable, lr: float, weight_decay: float = 0.0):
        groups = _groups(list(params))
        self.views: list[list[torch.Tensor]] = []
        self._grad_views: list[list[torch.Tensor]] = []
        self._ptrs: list[list[int]] = []
        flat_groups = []
        for group in groups:
            ps = group["params"]
            n = sum(p.numel() for p in ps)
            with torch.no_grad():
                data = torch.cat([p.detach().reshape(-1) for p in ps]) if n else ps[0].new_empty(0)
            buffer = torch.nn.Parameter(data)
            buffer.grad = torch.zeros_like(data)
            grads, offset = [], 0
            for p in ps:
                k = p.numel()
                p.data = data[offset : offset + k].view_as(p)
                p.grad = buffer.grad[offset : offset + k].view_as(p)
                grads.append(p.grad)
                offset += k
            self.views.append(ps)
            self._grad_views.append(grads)
            self._ptrs.append([p.data_ptr() for p in ps])
            flat_groups.append(dict(group, params=[buffer]))
        super().__init__(flat_groups, lr=lr, weight_decay=weight_decay, fused=True)

    def _gather(self) -> None:
        """Refuses a parameter whose storage moved; copies a replaced gradient back into the
        buffer (None as zero) and re-binds the view."""
        for ps, grads, ptrs in zip(self.views, self._grad_views, self._ptrs, strict=True):
            for p, g, ptr in zip(ps, grads, ptrs, strict=True):
                if p.data_ptr() != ptr:
                    raise RuntimeError(
                        "FlatAdam: a parameter's storage was replaced after the optimiser was "
                        "built (move or load the module before building it)"
                    )
                if p.grad is not g:
                    if p.grad is None:
                        g.zero_()
                    else:
                        g.copy_(p.grad)
                    p.grad = g

    @torch.no_grad()
    def step(self, closure=None):
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        else:
            loss = None
        self._gather()
        super().step()
        return loss

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Zeroes each group's gradient buffer (the parameters' gradients are its views)."""
        for group in self.param_groups:
            group["params"][0].grad.zero_()
        for ps, grads in zip(self.views, self._grad_views, strict=True):
            for p, g in zip(ps, grads, strict=True):
                if p.grad is not g:
                    p.grad = g

    def flat_grads(self) -> list[torch.Tensor]:
        """Each group's gradient buffer (after :meth:`_gather`, every parameter's gradient)."""
        self._gather()
        return [group["params"][0].grad for group in self.param_groups]

    def load_state_dict(self, state_dict: dict) -> None:
        """A FlatAdam's state, or a per-tensor Adam's over the same parameters (concatenated)."""
        saved = state_dict["param_groups"]
        if len(saved) == len(self.views) and any(
            len(g["params"]) != 1 for g in saved
        ):  # a per-tensor Adam's
            state_dict = self._concatenated(state_dict)
        super().load_state_dict(state_dict)

    def _concatenated(self, state_dict: dict) -> dict:
        saved, state = state_dict["param_groups"], state_dict["state"]
        groups, flat_state = [], {}
        for i, (group, ps) in enumerate(zip(saved, self.views, strict=True)):
            ids = group["params"]
            if len(ids) != len(ps):
                raise ValueError(
                    f"FlatAdam: parameter group {i} of the loaded state has {len(ids)} tensors, "
                    f"expected {len(ps)}"
                )
            entries = [state.get(k, {}) for k in ids]
            if any(entries):
                if not all(entries):
                    raise ValueError(
                        f"FlatAdam: parameter group {i} of the loaded state has Adam state for "
                        "some tensors only"
                    )
                steps = {float(e["step"]) for e in entries}
                if len(steps) != 1:
                    raise ValueError(
                        f"FlatAdam: parameter group {i} of the loaded state has tensors at "
                        f"different step counts {sorted(steps)}; expected one"
                    )
                flat = {"step": entries[0]["step"]}
                for key in entries[0]:
                    if key != "step":
                        flat[key] = torch.cat([e[key].reshape(-1) for e in entries])
                flat_state[i] = flat
            groups.append(dict(group, params=[i]))
        return {"state": flat_state, "param_groups": groups}
