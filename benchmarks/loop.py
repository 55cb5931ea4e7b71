"""Training-loop rate benchmark -> results/bench/loop.json and loop.md.

How much of the model's own step rate the `run` training loop keeps: in one process, on the same
train pairs, (a) the plain step (forward + losses + backward + the profile's gradient clipping +
Adam) on batches collated beforehand: one epoch of the loop (every train pair once, or
``train.max_steps_per_epoch`` of them, or ``--steps``), timed one by one; (b) the Lightning loop
exactly as `run` builds it (``build_trainer``: the profile's loader workers, validation every
epoch with RANSAC, checkpointing, logging) for :data:`LOOP_EPOCHS` of the profile's epochs (or
``--epochs``; under stage 2 an epoch is one validation interval, ``stage2.val_every`` steps), with
Lightning's SimpleProfiler splitting its wall time. The ratio of the mean plain step to the
loop's wall time per step is the share of the model's rate the loop keeps (target >= 0.90). Both
are means: a rate is steps over time, and the steps' times are skewed (the median plain step,
reported beside, is 3-6 % below the mean on cpu).

Usage: python benchmarks/loop.py [--data synthetic] [--train office] [--profile cpu] [--epochs N]
       [--set K=V]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
LOOP_EPOCHS = 2  # the loop's steady state: every epoch ends in a validation and a checkpoint
ACTIONS = (
    "run_training_batch",
    "[_TrainingEpochLoop].train_dataloader_next",
    "[_EvaluationLoop].val_next",
    "[Strategy]SingleDeviceStrategy.validation_step",
)  # + ModelCheckpoint's save (its key names its arguments)


def loop_config(profile: str, overrides: list[str], epochs: int = 0):
    """The profile's config for ``epochs`` loop epochs (0: :data:`LOOP_EPOCHS`, or the profile's
    train.epochs if fewer); under stage 2, whose steps set train.epochs, as ``stage2.steps``."""
    from mincd_bench.config import load_config

    base = load_config(profile, overrides)
    epochs = epochs or min(LOOP_EPOCHS, int(base.train.epochs))
    s = base.get("stage2") or {}
    if s.get("enabled") and s.get("steps") is not None:
        length = f"stage2.steps={epochs * int(s['val_every'])}"
    else:
        length = f"train.epochs={epochs}"
    return load_config(profile, overrides + [length])


def measure(args) -> dict:
    import torch
    from lightning.pytorch.profilers import SimpleProfiler

    from mincd_bench.bench.running.harness import build_trainer
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.models.trunk import init_path, load_trunk_into
    from mincd_bench.optim import adam

    cfg = loop_config(args.profile, list(args.set), args.epochs)
    args.epochs = int(cfg.train.epochs)
    dm = I2PDataModule(
        cfg, args.data, train_scenes=[args.train], seed=0, splits=("train",)
    )  # renders train/val only
    dm.prepare_data()
    dm.setup("fit")
    work = Path(tempfile.mkdtemp(prefix="loop-bench-"))

    def fresh():
        model = MatrMethod(cfg)
        if init_path(cfg) is not None and init_path(cfg).is_file():
            load_trunk_into(model, init_path(cfg))
        model.prepare(dm, cache_dir=work)
        dm.set_sample_transform(model.sample_transform())
        return model

    torch.manual_seed(0)
    model = fresh()
    loader = dm.train_dataloader()
    epoch = min(
        len(loader), int(cfg.train.max_steps_per_epoch or len(loader))
    )  # the loop's steps per epoch
    batches = [b for _, b in zip(range(args.steps or epoch), loader, strict=False)]
    opt = adam(
        model.parameters(), lr=float(cfg.train.lr), weight_decay=float(cfg.train.weight_decay)
    )
    clip = float(cfg.train.grad_clip or 0.0)
    times = []
    for i, batch in enumerate([batches[0]] + batches):  # the first warms up, untimed
        t = time.perf_counter()
        loss = model.compute_losses(model(batch), batch)["loss"]
        opt.zero_grad()
        loss.backward()
        if clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        opt.step()
        if i:
            times.append(time.perf_counter() - t)
    plain = statistics.fmean(times)

    model = fresh()
    profiler = SimpleProfiler(dirpath=str(work), filename="profile")
    trainer = build_trainer(cfg, work, progress=False, epochs=args.epochs, profiler=profiler)
    t = time.perf_counter()
    trainer.fit(model, datamodule=dm)
    wall = time.perf_counter() - t
    steps = trainer.global_step
    split = {}
    for action, durations in profiler.recorded_durations.items():
        if action in ACTIONS:
            split[action] = float(sum(durations))
        elif action.startswith("[Callback]ModelCheckpoint") and action.endswith(
            "on_validation_end"
        ):
            split["checkpoint save"] = float(sum(durations))
    loop = wall / steps
    return {
        "profile": args.profile,
        "data": args.data,
        "train": args.train,
        "epochs": args.epochs,
        "overrides": args.set,
        "train_pairs": len(dm.datasets["train"]),
        "val_pairs": len(dm.datasets["val"]),
        "num_workers": int(cfg.data.num_workers),
        "threads": torch.get_num_threads(),
        "plain_step_s": plain,
        "plain_step_median_s": statistics.median(times),
        "plain_steps_timed": len(times),
        "loop_wall_s": wall,
        "loop_steps": steps,
        "loop_step_s": loop,
        "ratio": plain / loop,
        "split_s": split,
    }


def markdown(r: dict, meta: dict) -> str:
    lines = [
        "# Training-loop rate",
        "",
        f"Machine: {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. Profile "
        f"`{r['profile']}`, data {r['data']}, train {r['train']} ({r['train_pairs']} pairs, "
        f"{r['val_pairs']} validation pairs), {r['epochs']} epochs, {r['num_workers']} loader "
        f"workers, {r['threads']} torch threads; allocator: "
        f"{meta.get('allocator', 'not recorded')}.",
        "",
        "| plain step, mean (s) | median (s) | loop per step (s) | loop wall (s) | steps | kept |",
        "|---|---|---|---|---|---|",
        f"| {r['plain_step_s']:.3f} | {r['plain_step_median_s']:.3f} | {r['loop_step_s']:.3f} | "
        f"{r['loop_wall_s']:.1f} | {r['loop_steps']} | {100 * r['ratio']:.0f} % |",
        "",
        "Where the loop's wall time goes (Lightning SimpleProfiler, s):",
        "",
        "| action | s | share |",
        "|---|---|---|",
    ]
    for action, s in sorted(r["split_s"].items(), key=lambda kv: -kv[1]):
        lines.append(f"| {action} | {s:.1f} | {100 * s / r['loop_wall_s']:.0f} % |")
    lines += [
        "",
        f"plain step = forward + losses + backward + clipping + Adam on batches collated "
        f"beforehand ({r['plain_steps_timed']} steps, each timed; kept = mean plain step / loop "
        f"per step); the loop = `run`'s Trainer (build_trainer) with its loader, validation, "
        "logging and checkpoints.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--train", default="office")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument(
        "--epochs",
        type=int,
        default=0,
        help=f"loop epochs (default: {LOOP_EPOCHS}, or the profile's train.epochs if fewer)",
    )
    ap.add_argument(
        "--steps", type=int, default=0, help="timed plain steps (default: one epoch of the loop)"
    )
    ap.add_argument("--out", type=Path, default=OUT, help="folder of loop.json and loop.md")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override, e.g. data.num_workers=1 (repeatable)",
    )
    args = ap.parse_args()
    from mincd_bench.processes import keep_freed_memory

    keep_freed_memory()  # as every CLI process (results/bench/allocator.md)
    import platform

    import torch

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    r = measure(args)
    meta = {
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "allocator": keep_freed_memory(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "loop.json").write_text(json.dumps({"meta": meta, "result": r}, indent=2) + "\n")
    (args.out / "loop.md").write_text(markdown(r, meta))
    print(
        f"[bench] loop keeps {100 * r['ratio']:.0f} % of the plain step rate "
        f"({r['plain_step_s']:.3f} vs {r['loop_step_s']:.3f} s); wrote {args.out / 'loop.md'}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
