"""Where the runs of a table execute: one GPU per local job, and the submitit (SLURM) job
parameters.

``table --jobs N`` on a machine with GPUs pins each of its N worker processes to one GPU
(``CUDA_VISIBLE_DEVICES``, set before the worker touches CUDA; the workers take the visible GPUs
in turn, so more jobs than GPUs share them); without GPUs nothing is pinned. ``--launcher slurm``
submits one array job per run; a job with ``--gpus-per-job G`` runs G tasks per node, one per GPU,
which Lightning's SLURM environment turns into the ranks of one DDP training (the suite launches
nothing itself). Everything here is pure planning, testable without GPUs or a cluster.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mincd_bench.errors import InputError


def visible_gpus() -> list[str]:
    """The GPUs this process may use: ``CUDA_VISIBLE_DEVICES`` if set, else every CUDA device."""
    given = os.environ.get("CUDA_VISIBLE_DEVICES")
    if given is not None:
        return [g.strip() for g in given.split(",") if g.strip() and g.strip() != "-1"]
    import torch

    return [str(i) for i in range(torch.cuda.device_count())]


def gpu_slots(jobs: int, gpus: list[str]) -> list[str | None]:
    """The GPU of each of ``jobs`` workers (in turn over ``gpus``); all None without GPUs."""
    return [gpus[i % len(gpus)] if gpus else None for i in range(jobs)]


def pin_worker(slots) -> None:
    """Process-pool initializer: takes the next slot from the queue ``slots`` and, when it names a
    GPU, makes it the only one this worker sees (before CUDA is initialised in the worker)."""
    gpu = slots.get()
    if gpu is not None:
        os.environ["CUDA_VISIBLE_DEVICES"] = gpu


@dataclass(frozen=True)
class SlurmOptions:
    """The cluster options of ``table --launcher slurm``."""

    partition: str | None = None
    account: str | None = None
    gpus_per_job: int = 1
    cpus_per_task: int = 8
    timeout_min: int = 24 * 60
    nodes: int = 1
    poll_s: float = 2.0

    def __post_init__(self):
        for name in ("gpus_per_job", "cpus_per_task", "timeout_min", "nodes"):
            low = 0 if name == "gpus_per_job" else 1
            if int(getattr(self, name)) < low:
                flag = {
                    "gpus_per_job": "--gpus-per-job",
                    "cpus_per_task": "--slurm-cpus",
                    "timeout_min": "--slurm-timeout-min",
                    "nodes": "--num-nodes",
                }[name]
                raise InputError(
                    f"{flag} {getattr(self, name)}", f"expected a whole number >= {low}"
                )


def submitit_parameters(cluster: str, jobs: int, opts: SlurmOptions) -> dict[str, Any]:
    """``AutoExecutor.update_parameters`` of a table's runs; ``cluster`` slurm | local."""
    params: dict[str, Any] = {"timeout_min": int(opts.timeout_min), "name": "mincd-bench"}
    if cluster == "slurm":
        params.update(
            nodes=int(opts.nodes),
            gpus_per_node=int(opts.gpus_per_job),
            tasks_per_node=max(1, int(opts.gpus_per_job)),  # one task = one DDP rank per GPU
            cpus_per_task=int(opts.cpus_per_task),
            slurm_array_parallelism=int(jobs),
        )
        if opts.partition:
            params["slurm_partition"] = opts.partition
        if opts.account:
            params["slurm_account"] = opts.account
    return params


def describe_submitit(
    cluster: str, runs: int, jobs: int, opts: SlurmOptions, folder: Path
) -> list[str]:
    """The dry-run's submitit plan: what would be submitted, with which parameters, logs where."""
    params = submitit_parameters(cluster, jobs, opts)
    lines = [
        f"submitit plan: {runs} {cluster} array jobs (at most {jobs} at once), logs in {folder}"
    ]
    lines += [f"  {k} = {v}" for k, v in sorted(params.items())]
    return lines


def describe_local(jobs: int, gpus: list[str]) -> list[str]:
    """The dry-run's local plan: the worker processes and the GPU each one sees."""
    if jobs == 1:
        return [
            f"local plan: runs one after another in this process on "
            f"{'GPUs ' + ','.join(gpus) if gpus else 'the CPU'}"
        ]
    where = ", ".join(
        f"job {i}: {'GPU ' + g if g is not None else 'CPU'}"
        for i, g in enumerate(gpu_slots(jobs, gpus))
    )
    return [f"local plan: {jobs} processes; {where}"]
