"""RegistrationMetrics and ExtraPairMetrics across processes (torchmetrics' own sync over gloo):
every rank computes the same result, each pair counted once although the distributed sampler
repeats pairs to pad."""

from __future__ import annotations

import json
import socket

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from mincd_bench.metrics.extra import ExtraPairMetrics
from mincd_bench.metrics.protocol import RegistrationMetrics, aggregate
from mincd_bench.metrics.registration import PairMetrics

PAIRS = [
    PairMetrics("a", "a/0", 5, 0.5, 0.1, 0.01, 1.0, 0.01),
    PairMetrics("a", "a/1", 5, 0.3, 0.2, 0.2, 4.0, 0.3),
    PairMetrics("b", "b/0", 5, 0.2, 0.3, 0.04, 2.0, 0.02),
]
# DistributedSampler(3 pairs, 2 replicas, shuffle=False) -> rank 0: 0, 2; rank 1: 1, 0 (padding
# repeats pair 0)
SHARDS = [[0, 2], [1, 0]]
EXTRA = [
    {"key_precision": 0.5, "key_count": 10.0},
    {"key_precision": float("nan"), "key_count": 30.0},
    {"key_precision": 0.25, "key_count": 4.0},
]


def _extra(indices) -> ExtraPairMetrics:
    metric = ExtraPairMetrics(["a", "b"])
    for i in indices:
        metric.update(PAIRS[i].scene, EXTRA[i], PAIRS[i].pair_id)
    return metric


def _rank(rank: int, port: int, out) -> None:
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    metric = RegistrationMetrics(["a", "b"])
    for i in SHARDS[rank]:
        metric.update(PAIRS[i])
    local = len(metric.pairs())
    out.put((rank, local, json.dumps(metric.compute()), json.dumps(_extra(SHARDS[rank]).compute())))
    dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_ranks_compute_the_single_process_result_counting_each_pair_once():
    from torch.utils.data import DistributedSampler

    assert [
        list(DistributedSampler(range(3), num_replicas=2, rank=r, shuffle=False)) for r in (0, 1)
    ] == SHARDS
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    port = _free_port()
    procs = [ctx.Process(target=_rank, args=(r, port, out)) for r in (0, 1)]
    for p in procs:
        p.start()
    results = sorted(out.get(timeout=120) for _ in procs)
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0
    single = json.dumps(aggregate(PAIRS))
    assert [r[1] for r in results] == [2, 2]  # each rank saw two pairs (rank 1 a repeat)
    assert (
        results[0][2] == results[1][2] == single
    )  # same on both ranks = one process on the 3 pairs
    extra = json.dumps(_extra([0, 1, 2]).compute())
    assert results[0][3] == results[1][3] == extra
    assert json.loads(extra)[1] == {
        "key_count": (20.0 + 4.0) / 2,
        "key_precision": (0.5 + 0.25) / 2,
    }
    per_scene, mean = json.loads(single)
    assert (
        mean["pairs"] == 3.0 and per_scene["a"]["pairs"] == 2.0 and per_scene["b"]["pairs"] == 1.0
    )


def test_a_repeated_pair_counts_once_in_one_process():
    metric = RegistrationMetrics(["a", "b"])
    for i in (0, 1, 2, 0):
        metric.update(PAIRS[i])
    assert json.dumps(metric.compute()) == json.dumps(aggregate(PAIRS))
    assert torch.cat(metric.pair_key).numel() == 4 and len(metric.pairs()) == 3
