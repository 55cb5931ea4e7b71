"""Device audit: inside forward, loss and metrics no suite code creates a tensor without saying
where (``device=``), so nothing lands on the CPU when the model and batch are on a GPU.

No GPU here, and the pipeline's host-side steps (cKDTree, OpenCV RANSAC) cannot run on the
``meta`` device; so a ``TorchFunctionMode`` (torch's own hook, the one ``with torch.device(...)``
uses) watches every tensor factory called from a ``mincd_bench`` file during one smoke step of
each method and collects those without ``device=``; ``torch.from_numpy`` (always a CPU tensor,
and outside the mode's reach) is wrapped for the duration and always counts.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from torch.overrides import TorchFunctionMode
from torch.utils._device import _device_constructors

import mincd_bench
from mincd_bench.methods import method_class
from mincd_bench.metrics.extra import ExtraPairMetrics
from mincd_bench.metrics.protocol import RegistrationMetrics
from tests.methods.batches import smoke_batch

FACTORIES = set(_device_constructors())
SUITE = str(Path(mincd_bench.__file__).parent)


class DeviceLessFactories(TorchFunctionMode):
    """Collects ``file:line torch.<factory>`` for each factory called from under ``root`` without
    ``device=``."""

    def __init__(self, root: str = SUITE):
        super().__init__()
        self.root, self.found = root, []

    def _note(self, name: str) -> None:
        frame = sys._getframe(2)
        while frame is not None and (
            "/torch/" in frame.f_code.co_filename
            or frame.f_code.co_filename == __file__
            and frame.f_code.co_name in ("_note", "__torch_function__", "from_numpy")
        ):
            frame = frame.f_back
        if frame is not None and frame.f_code.co_filename.startswith(self.root):
            where = (
                f"{Path(frame.f_code.co_filename).relative_to(Path(self.root).parent)}"
                f":{frame.f_lineno}"
            )
            self.found.append(f"{where} torch.{name}")

    def __enter__(self):
        original = self._from_numpy = torch.from_numpy

        def from_numpy(array):
            self._note("from_numpy")
            return original(array)

        torch.from_numpy = from_numpy
        return super().__enter__()

    def __exit__(self, *exc):
        torch.from_numpy = self._from_numpy
        return super().__exit__(*exc)

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in FACTORIES and kwargs.get("device") is None:
            self._note(func.__name__)
        return func(*args, **kwargs)


def test_the_audit_sees_a_factory_without_device():
    with DeviceLessFactories(root=str(Path(__file__).parent)) as audit:
        torch.zeros(3)
        torch.zeros(3, device="cpu")
        torch.from_numpy(torch.ones(2, device="cpu").numpy())
    assert [f.split(" ")[1] for f in audit.found] == ["torch.zeros", "torch.from_numpy"]


@pytest.mark.parametrize("method", ["matr", "diffpnp", "bpnp", "mincd"])
def test_forward_loss_and_metrics_create_no_tensor_without_a_device(method):
    from mincd_bench.config import load_config
    from mincd_bench.data.inputs import METHOD_INPUTS

    batch, limits = smoke_batch(METHOD_INPUTS.get(method, "matr"))
    overrides = {
        "diffpnp": ["diffpnp.start_epoch=0"],
        "bpnp": ["bpnp.warmup_share=0.0"],
        "mincd": ["mincd.warmup_share=0.0"],
    }.get(method, [])
    torch.manual_seed(0)
    module = method_class(method)(load_config("smoke", overrides).to_dict(), neighbor_limits=limits)
    metric = RegistrationMetrics(["box"])
    with DeviceLessFactories() as audit:
        losses = module.compute_losses(module(batch), batch)
        losses["loss"].backward()
        module.eval()
        with torch.no_grad():
            module._evaluate(batch, metric, ExtraPairMetrics(["box"]))
    assert audit.found == []
    assert torch.isfinite(losses["loss"]) and len(metric.pairs()) == 2
