"""Shared pieces of the training-step benchmarks (``benchmarks/gpu.py``, ``benchmarks/methods.py``).

A benchmarked step is what Lightning's ``training_step`` + backward + optimiser step do: forward,
:meth:`~mincd_bench.methods.base.MatrMethod.compute_losses`, ``zero_grad``, backward, Adam. Each
method is built as a training builds it (``train.init``: the committed trunk of the cpu profile,
scratch elsewhere; neighbour limits calibrated on the train set) with ``FULL_LOSS``: a variant's
own losses are on from the first step (the warm-ups off), its post-warm-up state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import torch

METHODS = ("matr", "diffpnp", "bpnp", "mincd")
FULL_LOSS = [
    "bpnp.warmup_share=0.0",
    "mincd.warmup_share=0.0",
    "diffpnp.start_epoch=0",
    "data.num_workers=0",
]


def build_method(method: str, cfg, dm, cache_dir: Path, seed: int = 0):
    """The LightningModule of ``method`` as a training starts it: seeded init, the trunk of
    ``train.init`` loaded (when not ``scratch``), neighbour limits calibrated on ``dm``'s train
    set."""
    from mincd_bench.methods import method_class
    from mincd_bench.models.trunk import init_path, load_trunk_into

    torch.manual_seed(seed)
    model = method_class(method)(cfg)
    trunk = init_path(cfg)
    if trunk is not None:
        load_trunk_into(model, trunk)
    model.prepare(dm, cache_dir=cache_dir)
    return model


def train_step(
    model, opt, batch, sync: Callable[[], None] = lambda: None, outputs_hook: Callable | None = None
) -> dict:
    """One timed training step; ``outputs_hook(outputs, batch) -> outputs`` may replace the model's
    outputs before the losses (e.g. GT-seeded correspondences). Returns the phase times (s), the
    scalar losses and the outputs' correspondence counts."""
    sync()
    t0 = time.perf_counter()
    outputs = model(batch)
    if outputs_hook is not None:
        outputs = outputs_hook(outputs, batch)
    sync()
    t1 = time.perf_counter()
    losses = model.compute_losses(outputs, batch)
    sync()
    t2 = time.perf_counter()
    opt.zero_grad()
    losses["loss"].backward()
    opt.step()
    sync()
    t3 = time.perf_counter()
    scalars = {k: float(v.detach()) for k, v in losses.items() if v.numel() == 1}
    return {
        "step_s": t3 - t0,
        "forward_s": t1 - t0,
        "losses_s": t2 - t1,
        "backward_s": t3 - t2,
        "losses": scalars,
        "correspondences": [int(o.corr_scores.numel()) for o in outputs],
    }
