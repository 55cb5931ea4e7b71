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
            "thread_choice": {
                "threads": 1,
                "budget": processes.thread_budget(),
                "busy": None,
                "measured_by": "$MINCD_TORCH_THREADS",
            },
        }
    finally:
        torch.set_num_threads(threads)
