"""scripts/gpu_check.sh and benchmarks/gpu.py, the parts that run without a GPU: the dry run's
plan, the refusal on a machine without one, and the benchmark itself on the CPU (smoke profile)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from mincd_bench.config import ROOT

SCRIPT = ROOT / "scripts" / "gpu_check.sh"


def _sh(*args, **env):
    return subprocess.run(
        ["bash", str(SCRIPT), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **env},
    )


def test_dry_run_prints_the_plan_and_runs_nothing():
    done = _sh(
        "--dry-run", VENV="/v", GPU_CHECK_DIR="/w", GPU_CHECK_STEPS="2", GPU_CHECK_WORKERS="4"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "+ scripts/bootstrap.sh",
        "+ /v/bin/python -c import torch; assert torch.cuda.is_available(), 'this torch build has "
        "no CUDA'; print(torch.cuda.get_device_name(0))",
        "+ /v/bin/mincd-bench data synth --dataset 7scenes --scenes office --frames 150 "
        "--sequences 3 --workers 4 --out /w/raw --quiet",
        "+ /v/bin/mincd-bench data prepare /w/raw --out /w/prepared --fragment-stride 5 --voxel "
        "0.02 --val-every 6",
        "+ env MINCD_RESULTS=/w/results /v/bin/mincd-bench run --method matr --train office --test "
        "office --data /w/prepared --profile smoke --accelerator gpu --devices 1 --logger "
        "tensorboard --force",
        "+ /v/bin/python benchmarks/gpu.py --data /w/prepared --device cuda --profile paper "
        "--steps 2 --smoke-record /w/results/runs/<run-id>/record.json",
        "gpu_check: dry run, nothing run",
    ]


def test_a_bad_argument_and_a_machine_without_gpu_are_refused():
    bad = _sh("--fast")
    assert (
        bad.returncode == 2
        and bad.stderr.strip() == "error: --fast: expected no argument or --dry-run"
    )
    if shutil.which("nvidia-smi"):
        pytest.skip("this machine has nvidia-smi")
    none = _sh()
    assert none.returncode == 3 and none.stdout == ""
    assert (
        none.stderr.strip()
        == "gpu_check: no CUDA GPU on this machine (nvidia-smi -L failed); nothing measured"
    )


def test_the_step_benchmark_on_the_cpu_writes_gpu_json_and_md(tiny_prepared, tmp_path):
    cmd = [
        sys.executable,
        "benchmarks/gpu.py",
        "--data",
        str(tiny_prepared),
        "--device",
        "cpu",
        "--profile",
        "smoke",
        "--steps",
        "1",
        "--out",
        str(tmp_path),
    ]
    done = subprocess.run(
        cmd,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    body = json.loads((tmp_path / "gpu.json").read_text())
    results = body["results"]
    assert [r["method"] for r in results] == ["matr", "diffpnp", "bpnp", "mincd"]
    assert all(r["steps_timed"] == 1 and r["device"] == "cpu" and r["step_s"] > 0 for r in results)
    assert results[0]["vs_matr"] == 1.0 and body["meta"]["profile"] == "smoke"
    md = (tmp_path / "gpu.md").read_text().splitlines()
    assert md[0] == "# GPU check"
    assert md[4] == "| method | params (M) | step fwd+bwd+Adam (s) | vs MATR | peak memory (MiB) |"
    assert [line.split(" | ")[0] for line in md[6:10]] == [
        "| matr",
        "| diffpnp",
        "| bpnp",
        "| mincd",
    ]
