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
