"""The optimiser every training and step benchmark uses: Adam with PyTorch's fused kernel.

The fused kernel updates all the tensors of a parameter group in one call, where the default
single-tensor Adam on the CPU makes about ten calls per tensor (about 3,800 ATen calls per MATR step
at the cpu profile); the update is the same to float rounding (``tests/test_optim.py``). It is used
where every parameter's device has the kernel (CPU, CUDA, ...), the single-tensor Adam elsewhere.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


def adam(
    params: Iterable, lr: float, weight_decay: float = 0.0, fused: bool = True
) -> torch.optim.Adam:
    """``torch.optim.Adam(params, lr, weight_decay=..., fused=True)``, or unfused where the fused
    kernel does not exist for the parameters' device (or ``fused=False``)."""
    params = list(params)
    if fused:
        try:
            return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)
        except RuntimeError:  # a device without the fused kernel
            pass
    return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)
