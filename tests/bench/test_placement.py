"""Where table runs go: one GPU per local job, the submitit plan and its sbatch script (no GPU, no
cluster)."""

from __future__ import annotations

import queue

import pytest

from mincd_bench.bench import runner
from mincd_bench.bench.reporting.specs import load_tables
from mincd_bench.bench.running import launchers
from mincd_bench.bench.running.placement import (
    SlurmOptions,
    describe_local,
    describe_submitit,
    gpu_slots,
    pin_worker,
    submitit_parameters,
    visible_gpus,
)
from mincd_bench.cli import main
from mincd_bench.errors import InputError
from tests.bench.fakes import gpu_echo_execute
from tests.bench.test_runner import env, results_tmp  # noqa: F401  (fixture)

SLURM = SlurmOptions(
    partition="gpu", account="proj", gpus_per_job=4, cpus_per_task=6, timeout_min=90, nodes=2
)


def test_jobs_take_the_visible_gpus_in_turn(monkeypatch):
    assert gpu_slots(3, ["0", "1"]) == ["0", "1", "0"]
    assert gpu_slots(2, []) == [None, None]
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,3")
    assert visible_gpus() == ["2", "3"]
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    assert visible_gpus() == []
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES")
    assert visible_gpus() == []  # this machine has no CUDA device


def test_a_worker_sees_only_its_gpu(monkeypatch):
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    slots = queue.Queue()
    for gpu in (None, "3"):
        slots.put(gpu)
    pin_worker(slots)
    assert "CUDA_VISIBLE_DEVICES" not in __import__("os").environ  # a CPU slot pins nothing
    pin_worker(slots)
    assert __import__("os").environ["CUDA_VISIBLE_DEVICES"] == "3"


def test_table_jobs_run_each_on_one_gpu(results_tmp, monkeypatch):  # noqa: F811
    monkeypatch.setattr(
        launchers, "visible_gpus", lambda: ["5", "7"]
    )  # the parent plans; spawned workers pin
    report = runner.run_tables(
        load_tables("6"), env(), executor=gpu_echo_execute, jobs=2, progress=False, render=False
    )
    seen = [r.hardware["CUDA_VISIBLE_DEVICES"] for r in report.outcome.records.values()]
    assert len(seen) == 3 and set(seen) <= {"5", "7"}


def test_submitit_parameters_and_the_sbatch_script_they_make(tmp_path, monkeypatch):
    params = submitit_parameters("slurm", 3, SLURM)
    assert params == {
        "timeout_min": 90,
        "name": "mincd-bench",
        "nodes": 2,
        "gpus_per_node": 4,
        "tasks_per_node": 4,
        "cpus_per_task": 6,
        "slurm_array_parallelism": 3,
        "slurm_partition": "gpu",
        "slurm_account": "proj",
    }
    assert submitit_parameters("local", 3, SLURM) == {"timeout_min": 90, "name": "mincd-bench"}
    assert (
        submitit_parameters("slurm", 1, SlurmOptions(gpus_per_job=0))["tasks_per_node"] == 1
    )  # a CPU job

    submitit = pytest.importorskip("submitit")
    from submitit.slurm.slurm import SlurmExecutor

    monkeypatch.setattr(
        SlurmExecutor, "affinity", classmethod(lambda cls: 1)
    )  # as if `srun` were here
    ex = submitit.AutoExecutor(
        folder=str(tmp_path), cluster="slurm"
    )  # the script is written, not submitted
    ex.update_parameters(**params)
    script = ex._executor._make_submission_file_text("python -m run", "uid")
    for line in (
        "#SBATCH --gpus-per-node=4",
        "#SBATCH --ntasks-per-node=4",
        "#SBATCH --nodes=2",
        "#SBATCH --cpus-per-task=6",
        "#SBATCH --time=90",
        "#SBATCH --partition=gpu",
        "#SBATCH --account=proj",
        "#SBATCH --job-name=mincd-bench",
    ):
        assert line in script.splitlines()


def test_plans_print_where_runs_go(tmp_path):
    assert describe_local(1, []) == [
        "local plan: runs one after another in this process on the CPU"
    ]
    assert describe_local(3, ["0", "1"]) == [
        "local plan: 3 processes; job 0: GPU 0, job 1: GPU 1, job 2: GPU 0"
    ]
    assert describe_submitit("slurm", 5, 3, SLURM, tmp_path) == [
        f"submitit plan: 5 slurm array jobs (at most 3 at once), logs in {tmp_path}",
        "  cpus_per_task = 6",
        "  gpus_per_node = 4",
        "  name = mincd-bench",
        "  nodes = 2",
        "  slurm_account = proj",
        "  slurm_array_parallelism = 3",
        "  slurm_partition = gpu",
        "  tasks_per_node = 4",
        "  timeout_min = 90",
    ]
    with pytest.raises(InputError, match="--gpus-per-job -1"):
        SlurmOptions(gpus_per_job=-1)


def test_table_dry_run_with_slurm_prints_the_submitit_plan(results_tmp, capsys):  # noqa: F811
    rc = main(
        [
            "table",
            "6",
            "--profile",
            "smoke",
            "--dry-run",
            "--launcher",
            "slurm",
            "--jobs",
            "2",
            "--gpus-per-job",
            "2",
            "--num-nodes",
            "1",
            "--slurm-partition",
            "gpu",
            "--slurm-account",
            "proj",
            "--slurm-timeout-min",
            "60",
            "--precision",
            "bf16-mixed",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("submitit plan: "))
    assert lines[start].startswith(
        "submitit plan: 3 slurm array jobs (at most 2 at once), logs in "
    )
    assert lines[start + 1 : start + 10] == [
        "  cpus_per_task = 8",
        "  gpus_per_node = 2",
        "  name = mincd-bench",
        "  nodes = 1",
        "  slurm_account = proj",
        "  slurm_array_parallelism = 2",
        "  slurm_partition = gpu",
        "  tasks_per_node = 2",
        "  timeout_min = 60",
    ]
    assert out.count("would run") >= 3
