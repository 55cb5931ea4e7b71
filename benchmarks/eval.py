"""Evaluation throughput -> results/bench/eval.json and eval.md.

Test pairs per second of ``mincd-bench eval --checkpoint results/trunk/matr-cpu.pt`` (MATR on the
cpu profile: inference, RANSAC at ``eval.ransac_iterations``, the metrics, the saved
correspondences) on the synthetic 7-Scenes test pairs of ``--scenes``. Each repeat runs the CLI in a
fresh results root and reads ``test_s`` from its record (the test loop alone: not the process start
or the model load). The machine's load at each start is stated beside it: a training running
beside the benchmark slows it, so measure with nothing else running. Every repeat must give the
same metrics (it is checked).

Usage: python benchmarks/eval.py [--scenes stairs] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
CLI = [sys.executable, "-c", "import sys; from mincd_bench.cli import main; sys.exit(main())"]
TRUNK = "results/trunk/matr-cpu.pt"


def one(scenes: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="mincd-eval-") as tmp:
        load = os.getloadavg()[0]
        env = {**os.environ, "MINCD_RESULTS": tmp}
        argv = ["eval", "--checkpoint", TRUNK, "--test", scenes, "--profile", "cpu"]
        subprocess.run(CLI + argv, env=env, cwd=ROOT, check=True, capture_output=True)
        (record,) = Path(tmp).glob("runs/*/record.json")
        body = json.loads(record.read_text())
    pairs = int(sum(m["pairs"] for m in body["metrics"].values()))
    test_s = float(body["timings"]["test_s"])
    return {
        "pairs": pairs,
        "test_s": test_s,
        "pairs_per_s": pairs / test_s,
        "load_at_start": load,
        "mean": body["mean"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="stairs", help="test scenes, comma-separated, or all")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    runs = []
    for i in range(args.repeats):
        runs.append(one(args.scenes))
        r = runs[-1]
        print(
            f"[{i + 1}/{args.repeats}] {r['pairs']} pairs in {r['test_s']:.1f} s: "
            f"{r['pairs_per_s']:.2f} pairs/s (load {r['load_at_start']:.2f} at start)",
            flush=True,
        )
    if any(r["mean"] != runs[0]["mean"] for r in runs):
        print(
            "error: benchmarks/eval.py: expected the same metrics in every repeat", file=sys.stderr
        )
        return 1
    rates = [r["pairs_per_s"] for r in runs]
    result = {
        "meta": {
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
            "python": platform.python_version(),
            "checkpoint": TRUNK,
            "profile": "cpu",
            "scenes": args.scenes,
            "repeats": args.repeats,
        },
        "runs": [{k: v for k, v in r.items() if k != "mean"} for r in runs],
        "mean": runs[0]["mean"],
        "pairs_per_s": {"median": statistics.median(rates), "min": min(rates), "max": max(rates)},
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "eval.json").write_text(json.dumps(result, indent=1) + "\n")
    lines = [
        "# Evaluation throughput",
        "",
        f"`python benchmarks/eval.py --scenes {args.scenes} --repeats {args.repeats}`: "
        f"`mincd-bench eval --checkpoint {TRUNK}` (MATR, cpu profile) on the synthetic 7-Scenes "
        f"test pairs of {args.scenes}; {result['meta']['machine']}. test_s is the test loop "
        "from the run's record; the load is the 1-minute load average at each start.",
        "",
        "| repeat | pairs | test_s | pairs/s | load at start |",
        "|---|---|---|---|---|",
    ]
    for i, r in enumerate(runs):
        lines.append(
            f"| {i + 1} | {r['pairs']} | {r['test_s']:.1f} | {r['pairs_per_s']:.2f} | "
            f"{r['load_at_start']:.2f} |"
        )
    p = result["pairs_per_s"]
    lines += [
        "",
        f"Median {p['median']:.2f} pairs/s (min {p['min']:.2f}, max {p['max']:.2f}); the same "
        "metrics in every repeat.",
    ]
    (OUT / "eval.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT / 'eval.json'} and {OUT / 'eval.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
