import hashlib
import os
import subprocess
import sys

import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from mincd_bench.processes import loader_threads, one_thread_per_process, thread_budget


class _Threads(Dataset):
    def __len__(self):
        return 4

    def __getitem__(self, index):
        return loader_threads()


def test_thread_budget_follows_omp_num_threads(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert thread_budget() == 3
    with one_thread_per_process():
        assert thread_budget() == 1
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert thread_budget() >= 1


def test_loader_threads_in_the_main_process_and_in_workers(monkeypatch):
    assert loader_threads() == torch.get_num_threads()
    monkeypatch.setenv("OMP_NUM_THREADS", "5")  # inherited by the workers: 5 // 2 each
    loader = DataLoader(_Threads(), batch_size=None, num_workers=2)
    assert [int(t) for t in loader] == [2, 2, 2, 2]


def test_threads_are_the_cpus_free_at_start(monkeypatch):
    from mincd_bench import processes

    monkeypatch.delenv(processes.THREADS_VARIABLE, raising=False)
    monkeypatch.setattr(processes.os, "cpu_count", lambda: 2)
    chosen = [processes.choose_threads(budget=2, busy=b).threads for b in (0.1, 0.6, 1.2, 2.0)]
    assert chosen == [2, 1, 1, 1]  # a training beside it (about one core busy): one thread
    assert processes.choose_threads(budget=1, busy=0.0).threads == 1  # a table's worker
    monkeypatch.setattr(processes.os, "cpu_count", lambda: 16)
    assert processes.choose_threads(budget=16, busy=3.4) == processes.ThreadChoice(
        13, 16, 3.4, "given"
    )
    monkeypatch.setenv(processes.THREADS_VARIABLE, "3")
    assert processes.choose_threads(budget=16, busy=0.0) == processes.ThreadChoice(
        3, 16, None, "$MINCD_TORCH_THREADS"
    )


def test_busy_cores_reads_the_cpu_counters_of_the_window(monkeypatch):
    from mincd_bench import processes

    samples = iter([(100.0, 1000.0), (160.0, 1200.0)])  # 60 of 200 jiffies busy: 30 %
    monkeypatch.setattr(processes, "_cpu_times", lambda: next(samples))
    monkeypatch.setattr(processes.time, "sleep", lambda s: None)
    monkeypatch.setattr(processes.os, "cpu_count", lambda: 4)
    busy, how = processes.busy_cores(0.3)
    assert (round(busy, 6), how) == (1.2, "/proc/stat over 0.3 s")


def test_the_choice_is_applied_once_and_reported(monkeypatch):
    from mincd_bench import processes

    threads = torch.get_num_threads()
    monkeypatch.setattr(processes, "_CHOSEN", None)
    monkeypatch.setenv(processes.THREADS_VARIABLE, "1")
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")
    try:
        first = processes.apply_threads()
        monkeypatch.setenv(processes.THREADS_VARIABLE, "2")
        assert processes.apply_threads() is first and torch.get_num_threads() == 1
        assert processes.thread_report() == {
            "torch_threads": 1,
            "omp_wait_policy": "PASSIVE",
            "allocator": "mmap threshold 32 MiB, trim threshold 256 MiB",
            "thread_choice": {
                "threads": 1,
                "budget": processes.thread_budget(),
                "busy": None,
                "measured_by": "$MINCD_TORCH_THREADS",
            },
        }
    finally:
        torch.set_num_threads(threads)


_STEP = """
import hashlib, sys, torch
from mincd_bench.processes import keep_freed_memory, ALLOCATOR_VARIABLE
from mincd_bench.geometry.epnp import solve_pnp
from mincd_bench.models.pose_head import PoseHead
said = keep_freed_memory()
torch.manual_seed(0)
torch.set_num_threads(1)
g = torch.Generator().manual_seed(1)
head = PoseHead(8, 8, dim=16, hidden=16, neighbors=4)
torch.nn.init.normal_(head.mlp[-1].weight, std=0.5)
f2, f3 = torch.randn(40, 8, requires_grad=True), torch.randn(300, 8, requires_grad=True)
ahead = torch.tensor([0, 0, 3.0])
bear = torch.nn.functional.normalize(torch.randn(40, 3, generator=g) + ahead, dim=1)
box = torch.tensor([2.0, 2.0, 3.0])
cam = torch.rand(4, 500, 3, generator=g) * box + torch.tensor([-1.0, -1.0, 1.0])
k = torch.tensor([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
pix = (cam @ k.t())[..., :2] / cam[..., 2:] + torch.randn(4, 500, 2, generator=g)
w = torch.rand(4, 500, generator=g, requires_grad=True)
digest = hashlib.sha256()
for _ in range(3):  # repeated: later steps reuse (or not) the memory earlier ones freed
    xi, _ = head(bear, f2, torch.randn(300, 3, generator=g), f3)
    res = solve_pnp(cam, pix, k, w)
    (xi.sum() + res.cloud_to_camera.sum()).backward()
    grads = [p.grad for p in head.parameters()]
    for t in (xi, res.cloud_to_camera, f2.grad, f3.grad, w.grad, *grads):
        digest.update(t.detach().contiguous().numpy().tobytes())
print(said)
print(digest.hexdigest())
"""


def _step_in_a_process(malloc: str | None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "MINCD_MALLOC"}
    if malloc is not None:
        env["MINCD_MALLOC"] = malloc
    out = subprocess.run(
        [sys.executable, "-c", _STEP], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.split("\n")[:2]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_kept_memory_changes_no_number_of_a_training_computation():
    """The pose head and the EPnP+LM layer, forward and backward three times: the same bits with
    glibc's defaults and with freed memory kept, and each process says which it ran."""
    tuned, default = _step_in_a_process(None), _step_in_a_process("default")
    assert tuned[0] == "mmap threshold 32 MiB, trim threshold 256 MiB"
    assert default[0] == "malloc defaults ($MINCD_MALLOC=default)"
    assert tuned[1] == default[1] and len(tuned[1]) == len(hashlib.sha256().hexdigest())


def test_the_allocator_is_set_once(monkeypatch):
    from mincd_bench import processes

    monkeypatch.setattr(processes, "_ALLOCATOR", None)
    monkeypatch.setenv(processes.ALLOCATOR_VARIABLE, "default")
    assert processes.keep_freed_memory() == "malloc defaults ($MINCD_MALLOC=default)"
    monkeypatch.delenv(processes.ALLOCATOR_VARIABLE)
    assert processes.keep_freed_memory() == "malloc defaults ($MINCD_MALLOC=default)"  # kept
