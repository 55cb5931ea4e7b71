"""MATR speed/memory benchmark -> results/bench/matr.json and matr.md.

Per profile (smoke, cpu, paper): parameter counts per module, forward+backward time of one
training step (median of a few after a warm-up; the paper profile: one step), peak resident
memory of the process (each profile runs in its own subprocess), and data-loading throughput
(DataModule collate with the KPConv pyramid, pairs/s) next to training throughput (steps/s).

Usage: python benchmarks/matr.py [--data synthetic|PATH] [--profiles smoke,cpu,paper] [--steps N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
TRAIN_SCENE = "office"  # the batches: train pairs of office (only its train split is rendered)


def measure(profile: str, data: str, steps: int) -> dict:
    import torch

    from mincd_bench.config import load_config
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.optim import adam

    torch.manual_seed(0)
    cfg = load_config(profile, ["data.num_workers=0"])
    dm = I2PDataModule(
        cfg, data, train_scenes=[TRAIN_SCENE], seed=0, splits=("train",)
    )  # renders (the stand-in) and reads only what it trains on
    dm.prepare_data()
    dm.setup("fit")
    method = MatrMethod(cfg)
    t0 = time.perf_counter()
    method.prepare(dm, cache_dir=OUT / "cache")
    calib_s = time.perf_counter() - t0
    dm.set_sample_transform(method.sample_transform())
    loader = dm.train_dataloader()
    params = {
        name: sum(p.numel() for p in mod.parameters())
        for name, mod in method.model.named_children()
    }
    params["total"] = sum(p.numel() for p in method.model.parameters())

    n_load = max(steps + 1, 3)
    batches, load_times = [], []
    it = iter(loader)
    for _ in range(n_load):
        t = time.perf_counter()
        batches.append(next(it))
        load_times.append(time.perf_counter() - t)

    opt = adam(method.parameters(), lr=1e-4)  # the training's fused Adam
    step_times, fwd_times = [], []
    for i, batch in enumerate(batches[: steps + 1]):
        t = time.perf_counter()
        outputs = method(batch)
        losses = method.compute_losses(outputs, batch)
        t_f = time.perf_counter()
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        if i > 0 or steps == 0:  # the first step warms up allocators and caches
            step_times.append(time.perf_counter() - t)
            fwd_times.append(t_f - t)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # MiB (Linux: KiB)
    step = statistics.median(step_times)
    load = statistics.median(load_times)
    return {
        "profile": profile,
        "image_size": cfg.data.image_size,
        "max_points": cfg.data.max_points,
        "points_in_batch": int(batches[0].points[0].shape[0]),
        "parameters": params,
        "step_s": step,
        "forward_s": statistics.median(fwd_times),
        "steps_timed": len(step_times),
        "peak_rss_mib": rss,
        "load_s_per_pair": load,
        "load_pairs_per_s": 1.0 / load,
        "train_steps_per_s": 1.0 / step,
        "loader_bound": load > step,
        "neighbor_calibration_s": calib_s,
        "neighbor_limits": method.hparams.neighbor_limits,
        "threads": torch.get_num_threads(),
    }


def markdown(results: list[dict], meta: dict) -> str:
    lines = [
        "# MATR benchmark",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. "
        f"Data: {meta['data']}, the train pairs of {TRAIN_SCENE}. One process per profile; peak "
        "RSS of that process.",
        "",
        "| profile | image | points | params (M) | step fwd+bwd (s) | forward (s) | peak RSS (GiB) "
        "| loading (pairs/s) | training (steps/s) | loader-bound |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['profile']} | {r['image_size'][0]}x{r['image_size'][1]} | "
            f"{r['points_in_batch']} | {r['parameters']['total'] / 1e6:.2f} | {r['step_s']:.3f} | "
            f"{r['forward_s']:.3f} | {r['peak_rss_mib'] / 1024:.2f} | {r['load_pairs_per_s']:.2f} "
            f"| {r['train_steps_per_s']:.2f} | {'yes' if r['loader_bound'] else 'no'} |"
        )
    lines += [
        "",
        "Parameters per module (paper Table 8: MATR 28.2 M):",
        "",
        "| profile | " + " | ".join(results[0]["parameters"]) + " |",
        "|---" * (len(results[0]["parameters"]) + 1) + "|",
    ]
    for r in results:
        lines.append(
            f"| {r['profile']} | "
            + " | ".join(f"{v / 1e6:.3f} M" for v in r["parameters"].values())
            + " |"
        )
    lines += [
        "",
        "Loading runs in the main process here (num_workers=0); training uses "
        "`data.num_workers` worker processes, so the loader is not the bottleneck when "
        "loading pairs/s exceeds training steps/s.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--profiles", default="smoke,cpu,paper")
    ap.add_argument("--steps", type=int, default=3, help="timed steps per profile (paper: 1)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    from mincd_bench.processes import keep_freed_memory

    keep_freed_memory()  # as every CLI process (results/bench/allocator.md)
    if args.one:  # child process: one profile, JSON on stdout
        steps = 1 if args.one == "paper" else args.steps
        print("RESULT " + json.dumps(measure(args.one, args.data, steps)))
        return
    import torch

    results = []
    for profile in args.profiles.split(","):
        print(f"[bench] MATR {profile} ...", flush=True)
        proc = subprocess.run(
            [
                sys.executable,
                __file__,
                "--one",
                profile,
                "--data",
                args.data,
                "--steps",
                str(args.steps),
            ],
            capture_output=True,
            text=True,
            env={**os.environ, "WANDB_MODE": "offline"},
        )
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode != 0 or not line:
            sys.stderr.write(proc.stderr[-4000:])
            raise SystemExit(f"benchmark of profile {profile} failed")
        results.append(json.loads(line[0][7:]))
        r = results[-1]
        print(
            f"[bench]   step {r['step_s']:.3f} s, peak RSS {r['peak_rss_mib'] / 1024:.2f} GiB, "
            f"{r['parameters']['total'] / 1e6:.2f} M params",
            flush=True,
        )
    meta = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "data": args.data,
        "cuda": torch.cuda.is_available(),
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "matr.json").write_text(json.dumps({"meta": meta, "results": results}, indent=2) + "\n")
    (OUT / "matr.md").write_text(markdown(results, meta))
    print(f"[bench] wrote {OUT / 'matr.json'} and {OUT / 'matr.md'}")


if __name__ == "__main__":
    main()
