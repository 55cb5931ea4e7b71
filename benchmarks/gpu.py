"""Training-step benchmark of the four methods on one device -> results/bench/gpu.json and gpu.md.

Per method (paper profile by default): forward+loss+backward+Adam step time (median over the
timed steps after one warm-up step, the device synchronised around each), peak device memory
(CUDA: ``torch.cuda.max_memory_allocated``; CPU: peak RSS of the process), and the ratios:
each method's step against MATR's on the same device, and MATR's against the CPU step of
``results/bench/matr.json`` (same profile) when that file has one. A variant's pose / keypoint
terms are on from the first step (warm-ups off), so the step timed is its full loss.
``scripts/gpu_check.sh`` runs it on a GPU; ``--device cpu --profile smoke`` runs it anywhere.

Usage: python benchmarks/gpu.py --data PATH [--device cuda] [--profile paper] [--methods ...]
                                [--steps N] [--out DIR] [--smoke-record record.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import time
from pathlib import Path

from mincd_bench.bench.reporting.records import read_record
from mincd_bench.bench.running.step_timing import FULL_LOSS, METHODS, build_method, train_step
from mincd_bench.optim import adam

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"


def measure(method: str, profile: str, data: str, device: str, steps: int) -> dict:
    """One method's step time and peak memory on ``device`` (``steps`` timed after one warm-up)."""
    import torch
    from lightning.fabric.utilities.apply_func import move_data_to_device

    from mincd_bench.config import _wrap, load_config
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.data.inputs import resolve_inputs

    cfg = _wrap(
        resolve_inputs(load_config(profile, FULL_LOSS + ["train.init=scratch"]), method)
    )  # the method's inputs
    dm = I2PDataModule(cfg, data, seed=0)
    dm.prepare_data()
    dm.setup("fit")
    model = build_method(method, cfg, dm, OUT / "cache")
    dm.set_sample_transform(model.sample_transform())
    it = iter(dm.train_dataloader())
    batches = [next(it) for _ in range(steps + 1)]
    dev = torch.device(device)
    model = model.to(dev).train()
    opt = adam(model.parameters(), lr=1e-4)  # the training's fused Adam
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    times = []
    for i, batch in enumerate(batches):
        step = train_step(model, opt, move_data_to_device(batch, dev), sync)
        if i > 0:  # the first step warms up kernels, allocators and caches
            times.append(step["step_s"])
    peak = (
        torch.cuda.max_memory_allocated(dev)
        if dev.type == "cuda"
        else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    )
    return {
        "method": method,
        "profile": profile,
        "device": str(dev),
        "step_s": statistics.median(times),
        "steps_timed": len(times),
        "peak_memory_mib": peak / 2**20,
        "memory_kind": "cuda max_memory_allocated" if dev.type == "cuda" else "process peak RSS",
        "parameters_m": sum(p.numel() for p in model.parameters()) / 1e6,
    }


def add_ratios(results: list[dict], cpu_bench: Path) -> dict | None:
    """Each result's ``vs_matr`` (step / MATR's step); returns the CPU comparison if ``cpu_bench``
    has the profile."""
    matr = next((r for r in results if r["method"] == "matr"), None)
    for r in results:
        r["vs_matr"] = r["step_s"] / matr["step_s"] if matr else None
    if matr is None or not cpu_bench.is_file():
        return None
    cpu = next(
        (
            r
            for r in json.loads(cpu_bench.read_text())["results"]
            if r["profile"] == matr["profile"]
        ),
        None,
    )
    if cpu is None:
        return None
    return {
        "cpu_matr_step_s": cpu["step_s"],
        "speedup": cpu["step_s"] / matr["step_s"],
        "source": str(cpu_bench),
    }


def markdown(results: list[dict], meta: dict) -> str:
    lines = [
        "# GPU check",
        "",
        f"Device: {meta['device_name']}; torch {meta['torch']} (CUDA {meta['cuda']}); "
        f"{meta['date']}. Data: {meta['data']}; profile {meta['profile']}; median of "
        f"{meta['steps']} steps after a warm-up, full losses from the first step.",
        "",
        "| method | params (M) | step fwd+bwd+Adam (s) | vs MATR | peak memory (MiB) |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        ratio = f"{r['vs_matr']:.2f}x" if r["vs_matr"] is not None else "-"
        lines.append(
            f"| {r['method']} | {r['parameters_m']:.2f} | {r['step_s']:.3f} | {ratio} | "
            f"{r['peak_memory_mib']:.0f} |"
        )
    lines.append("")
    lines.append(f"Memory: {results[0]['memory_kind']}." if results else "No method measured.")
    cpu = meta.get("cpu_comparison")
    if cpu:
        lines.append(
            f"MATR on this device vs the CPU step of `{Path(cpu['source']).name}` "
            f"({cpu['cpu_matr_step_s']:.3f} s): {cpu['speedup']:.1f}x faster."
        )
    smoke = meta.get("smoke_run")
    if smoke:
        t = smoke.get("trainer", {}).get("fit") or {}
        lines.append(
            f"Smoke training: record `{smoke['record']}`, trained on {t.get('accelerator')} "
            f"({t.get('device_name', t.get('root_device'))}), precision {t.get('precision')}, "
            f"{smoke['train_steps']:.0f} steps in {smoke['train_s']:.1f} s."
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", required=True, help="a prepared dataset path or a synthetic name")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument(
        "--steps", type=int, default=3, help="timed steps per method (after one warm-up step)"
    )
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--smoke-record", type=Path, help="a run record of the smoke training to cite")
    args = ap.parse_args()
    import torch

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("gpu.py: torch sees no CUDA device (install the CUDA build of torch)")
    results = []
    for method in args.methods.split(","):
        print(f"[gpu] {method} on {args.device} ({args.profile}) ...", flush=True)
        results.append(measure(method, args.profile, args.data, args.device, args.steps))
        print(
            f"[gpu]   step {results[-1]['step_s']:.3f} s, peak "
            f"{results[-1]['peak_memory_mib']:.0f} MiB",
            flush=True,
        )
    meta = {
        "device_name": torch.cuda.get_device_name(0)
        if args.device.startswith("cuda")
        else platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "data": args.data,
        "profile": args.profile,
        "steps": args.steps,
        "cpu_comparison": add_ratios(results, OUT / "matr.json"),
    }
    if args.smoke_record:
        rec = read_record(args.smoke_record)
        meta["smoke_run"] = {
            "record": str(args.smoke_record),
            "trainer": rec.trainer,
            "train_steps": rec.counts.train_steps,
            "train_s": rec.timings.train_s,
        }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu.json").write_text(
        json.dumps({"meta": meta, "results": results}, indent=2) + "\n"
    )
    (args.out / "gpu.md").write_text(markdown(results, meta))
    print(f"[gpu] wrote {args.out / 'gpu.json'} and {args.out / 'gpu.md'}")


if __name__ == "__main__":
    main()
