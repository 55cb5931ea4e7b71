"""A deterministic fake executor for the runner tests (tests only: it fabricates records).

Metrics are a hash of (run id, scene), so every run gives different, reproducible numbers. Knobs by
environment variable, so that they also reach spawned processes and submitit jobs:
MINCD_FAKE_LOG (append each executed run id to this file), MINCD_FAKE_FAIL (raise for this method),
MINCD_FAKE_INTERRUPT_AT (raise KeyboardInterrupt when this many runs are already logged).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from mincd_bench.bench.reporting.records import RunRecord, RunSpec, Timings

SCENES = {
    "synthetic": ("chess", "fire", "heads", "office", "pumpkin", "kitchen", "stairs"),
    "synthetic-rgbdv2-like": tuple(f"S{k}" for k in range(1, 8)),
    "synthetic-scannet-like": tuple(f"S{k}" for k in range(1, 8)),
    "synthetic-realsense-like": tuple(f"S{k}" for k in range(1, 8)),
}
HARDWARE = {"platform": "test", "python": "3", "torch": "0.0-test", "cpu_count": 2, "cuda": False}


def _u(text: str) -> float:
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF


def fake_metrics(spec: RunSpec) -> dict[str, dict[str, float]]:
    data = spec.test_data or spec.data
    out = {}
    for scene in spec.test or SCENES.get(data, ("scene_a", "scene_b")):
        u = _u(f"{spec.run_id}/{scene}")
        m = {
            "IR": round(0.2 + 0.6 * u, 4),
            "FMR": round(0.5 + 0.5 * u, 4),
            "PIR": round(0.3 + 0.5 * u, 4),
            "RR@0.05": round(0.1 + 0.8 * u, 4),
            "RR@0.1": round(0.2 + 0.8 * u, 4),
            "RRE": round(5 * (1 - u), 3),
            "RTE": round(0.1 * (1 - u), 4),
            "pairs": 10.0,
        }
        if spec.method == "mincd":
            m.update(
                key_precision=round(0.3 + 0.3 * u, 4),
                key_recall=round(0.4 + 0.4 * u, 4),
                key_count=float(int(3000 + 10000 * u)),
            )
        out[scene] = m
    return out


def fake_record(spec: RunSpec, metrics=None) -> RunRecord:
    metrics = fake_metrics(spec) if metrics is None else metrics
    keys = next(iter(metrics.values())).keys() if metrics else ()
    mean = {k: sum(m[k] for m in metrics.values()) / len(metrics) for k in keys}
    return RunRecord(
        spec=spec,
        metrics=metrics,
        mean=mean,
        config={"fake": True},
        data={"name": spec.data},
        timings=Timings(test_s=0.0, train_s=0.0),
        git_commit="0123456789abcdef",
        hardware=dict(HARDWARE),
        created="2000-01-01T00:00:00+00:00",
    )


def fake_execute(spec: RunSpec, progress: bool = True) -> RunRecord:
    log = os.environ.get("MINCD_FAKE_LOG")
    if log:
        done = Path(log).read_text().split() if Path(log).is_file() else []
        stop = os.environ.get("MINCD_FAKE_INTERRUPT_AT")
        if stop and len(done) >= int(stop):
            raise KeyboardInterrupt
    if os.environ.get("MINCD_FAKE_FAIL") == spec.method:
        raise RuntimeError(f"fake failure of {spec.method}")
    record = fake_record(spec)
    if log:
        with open(log, "a") as fh:
            fh.write(spec.run_id + "\n")
    return record


def executed(log: Path) -> list[str]:
    return Path(log).read_text().split() if Path(log).is_file() else []


def gpu_echo_execute(spec: RunSpec, progress: bool = True) -> RunRecord:
    """``fake_execute`` whose record says which GPUs its process was given
    (``CUDA_VISIBLE_DEVICES``)."""
    record = fake_execute(spec, progress)
    record.hardware["CUDA_VISIBLE_DEVICES"] = os.environ.get("CUDA_VISIBLE_DEVICES")
    return record
