"""Freed memory kept (``processes.keep_freed_memory``) against glibc's malloc defaults ->
results/bench/allocator.json and allocator.md.

A setting of the allocator holds for a whole process (glibc's adaptive mmap threshold cannot be
restored once set), so the two configurations run in separate child processes that alternate,
``--rounds`` times each, on the same work: the MATR training step of the profile (forward,
losses, backward, Adam; the methods benchmark's build: the committed trunk, own losses on) on the
same train batches of office, and before it the +Diff. PnP layer (EPnP + LM, forward and backward,
B = 16, N = 1000, one torch thread: the PnP benchmark's speed case). Per timed step: wall and CPU
time, minor page faults and system time (``getrusage``). Step ``k`` of round ``r`` in the two
configurations is a pair (the same batch); the ratio kept / defaults is the ratio of the medians
with a 95 % bootstrap interval over the pairs (:mod:`mincd_bench.bench.reporting.paired`). No
number changes with the allocator (tests/test_processes.py); only the time does.

Usage: python benchmarks/allocator.py [--rounds 3] [--steps 8] [--threads 2] [--profile cpu]
       [--data synthetic] [--train office]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
CONFIGS = ("default", "kept")  # $MINCD_MALLOC=default | the suite's setting
WORK = ("EPnP+LM layer", "MATR step")


def child(steps: int, threads: int, profile: str, data: str, train: str) -> dict:
    """In this process (its allocator already set by its environment): ``steps`` timed rounds of
    each piece of :data:`WORK` after one warm-up each."""
    import resource
    import tempfile

    import torch

    from mincd_bench.processes import keep_freed_memory

    allocator = keep_freed_memory()
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from pnp import K, problems

    from mincd_bench.bench.running.step_timing import FULL_LOSS, build_method, train_step
    from mincd_bench.config import load_config
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.geometry.epnp import solve_pnp
    from mincd_bench.optim import adam

    cfg = load_config(profile, FULL_LOSS)
    dm = I2PDataModule(cfg, data, train_scenes=[train], seed=0, splits=("train",))
    dm.prepare_data()
    dm.setup("fit")
    model = build_method("matr", cfg, dm, Path(tempfile.mkdtemp(prefix="allocator-")))
    dm.set_sample_transform(model.sample_transform())
    batches = [b for _, b in zip(range(steps + 1), dm.train_dataloader(), strict=False)]
    model.train()
    opt = adam(model.parameters(), lr=1e-5)

    def matr_step(k: int) -> None:
        train_step(model, opt, batches[k % len(batches)])

    p, u, _ = problems(16, 1000, noise=1.0, seed=40)
    w = torch.rand(16, 1000, generator=torch.Generator().manual_seed(41), dtype=torch.float64)
    inputs = [t.float().requires_grad_() for t in (p, u, w)]

    def epnp(k: int) -> None:
        solve_pnp(inputs[0], inputs[1], K.float(), inputs[2]).cloud_to_camera.sum().backward()

    out = {"allocator": allocator, "threads": threads}
    for name, work, n_threads in zip(WORK, (epnp, matr_step), (1, threads), strict=True):
        torch.set_num_threads(n_threads)
        work(0)  # warm-up
        rows = []
        for k in range(1, steps + 1):
            before = resource.getrusage(resource.RUSAGE_SELF)
            wall, cpu = time.perf_counter(), time.process_time()
            work(k)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            after = resource.getrusage(resource.RUSAGE_SELF)
            rows.append(
                {
                    "wall_s": wall,
                    "cpu_s": cpu,
                    "minor_faults": after.ru_minflt - before.ru_minflt,
                    "system_s": after.ru_stime - before.ru_stime,
                }
            )
        out[name] = rows
    out["max_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def run_child(config: str, args) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MINCD_MALLOC"}
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if config == "default":
        env["MINCD_MALLOC"] = "default"
    cmd = [sys.executable, __file__, "--child", "--steps", str(args.steps)]
    cmd += ["--threads", str(args.threads), "--profile", args.profile, "--data", args.data]
    cmd += ["--train", args.train]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def summarise(runs: dict[str, list[dict]]) -> dict:
    from mincd_bench.bench.reporting.paired import paired_ratio

    out = {}
    for name in WORK:
        rows = {c: [row for run in runs[c] for row in run[name]] for c in CONFIGS}
        entry = {}
        for c in CONFIGS:
            entry[c] = {
                key: statistics.median(r[key] for r in rows[c])
                for key in ("wall_s", "cpu_s", "minor_faults", "system_s")
            }
        for key in ("wall_s", "cpu_s"):
            entry[f"ratio_{key}"] = paired_ratio(
                [r[key] for r in rows["kept"]], [r[key] for r in rows["default"]]
            ).to_dict()
        entry["pairs"] = len(rows["kept"])
        out[name] = entry
    out["max_rss_mib"] = {c: max(run["max_rss_mib"] for run in runs[c]) for c in CONFIGS}
    out["allocator"] = {c: runs[c][0]["allocator"] for c in CONFIGS}
    return out


def markdown(result: dict, meta: dict) -> str:
    def ratio(r):
        if r["low"] is None:
            return f"x{r['ratio']:.2f} (too few pairs for an interval)"
        return f"x{r['ratio']:.2f} [{r['low']:.2f}, {r['high']:.2f}]"

    lines = [
        "# Freed memory kept vs glibc's malloc defaults",
        "",
        f"`python benchmarks/allocator.py --rounds {meta['rounds']} --steps {meta['steps']} "
        f"--threads {meta['threads']}`: profile `{meta['profile']}`, data {meta['data']} (train "
        f"{meta['train']}); {meta['machine']}, {meta['cpus']} CPUs, torch "
        f"{meta['torch']}, {meta['date']}; load average {meta['load_start']:.2f} at the start, "
        f"{meta['load_end']:.2f} at the end. The two configurations in alternating child "
        f"processes, {meta['rounds']} rounds, {meta['steps']} timed steps each after one warm-up; "
        f"medians per step; ratio = kept / defaults with a 95 % bootstrap interval over the paired "
        f"steps.",
        "",
        f"- defaults: {result['allocator']['default']}",
        f"- kept: {result['allocator']['kept']}",
        "",
        "| work | config | wall (ms) | CPU (ms) | minor page faults | system time (ms) |",
        "|---|---|---|---|---|---|",
    ]
    for name in WORK:
        e = result[name]
        for c in CONFIGS:
            m = e[c]
            lines.append(
                f"| {name} | {c} | {1e3 * m['wall_s']:.1f} | {1e3 * m['cpu_s']:.1f} | "
                f"{m['minor_faults']:.0f} | {1e3 * m['system_s']:.1f} |"
            )
    lines += [
        "",
        "| work | pairs | wall, kept / defaults | CPU, kept / defaults |",
        "|---|---|---|---|",
    ]
    for name in WORK:
        e = result[name]
        lines.append(
            f"| {name} | {e['pairs']} | {ratio(e['ratio_wall_s'])} | {ratio(e['ratio_cpu_s'])} |"
        )
    rss = result["max_rss_mib"]
    lines += [
        "",
        f"Peak RSS of a child process: defaults {rss['default']:.0f} MiB, kept "
        f"{rss['kept']:.0f} MiB.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--train", default="office")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.steps, args.threads, args.profile, args.data, args.train)))
        return
    import torch

    load_start = os.getloadavg()[0]
    runs: dict[str, list[dict]] = {c: [] for c in CONFIGS}
    for r in range(args.rounds):
        for config in CONFIGS if r % 2 == 0 else CONFIGS[::-1]:
            print(f"[bench] allocator: round {r + 1}/{args.rounds}, {config}", file=sys.stderr)
            runs[config].append(run_child(config, args))
    meta = {
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "rounds": args.rounds,
        "steps": args.steps,
        "threads": args.threads,
        "profile": args.profile,
        "data": args.data,
        "train": args.train,
        "load_start": load_start,
        "load_end": os.getloadavg()[0],
    }
    result = summarise(runs)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "allocator.json").write_text(
        json.dumps({"meta": meta, "result": result, "runs": runs}, indent=2) + "\n"
    )
    (args.out / "allocator.md").write_text(markdown(result, meta))
    for name in WORK:
        r = result[name]["ratio_wall_s"]
        print(f"[bench] {name}: kept / defaults x{r['ratio']:.2f} wall", file=sys.stderr)
    print(f"[bench] wrote {args.out / 'allocator.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
