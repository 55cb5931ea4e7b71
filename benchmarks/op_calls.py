"""ATen calls per MATR training step, before and after -> results/bench/op_calls.json and .md.

The cpu profile's step is dispatch-bound: its time follows the number of ATen calls more than
their arithmetic. This counts them, per phase (forward, losses, backward, optimiser: zero_grad +
Adam), with ``torch.profiler`` on one step, and times the unprofiled step, for two versions of
the code on the same batches:

- ``before``: the tree of git revision ``--before`` (``git archive``, unpacked into a temporary
  folder; its own configs and committed trunk), the code these optimisations started from;
- ``after``: this checkout.

Both versions read one prepared folder, rendered and prepared by this checkout before the first
round (the other version is handed its path, and a scratch data root for anything it would render:
its own stand-in spec must never rewrite the shared one). Each version runs in its own
subprocess, the two alternating ``--rounds`` times so that a change in the machine's load falls on
both; the step time is the median over every timed step of a
version, with the share of after/before per round. Calls are counted twice: ``all`` is every
``aten::`` event (an op and the ATen ops it calls: what dispatch costs), ``top`` only those not
inside another ATen op (the calls the Python code makes).

Usage: python benchmarks/op_calls.py [--profile cpu] [--data synthetic] [--scene office]
       [--before REV] [--steps 3] [--rounds 3]
Writes under ``$MINCD_RESULTS/bench`` (default results/bench).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEFORE = "adcc10e"  # the trunk these optimisations started from
PHASES = ("forward", "losses", "backward", "optimizer")
TRAIN_SCENE = "office"  # the default train scene the step is timed on (only it is rendered)


def _count(prof) -> dict:
    """Per phase ``{"all": n, "top": n}`` of the ``aten::`` events of a profiled step, and the most
    frequent top-level ops."""
    from collections import Counter

    events = list(prof.events())
    ranges = [
        (e.name[len("phase:") :], e.time_range.start, e.time_range.end)
        for e in events
        if e.name.startswith("phase:")
    ]
    counts = {p: {"all": 0, "top": 0} for p in PHASES}
    top_ops = Counter()
    for e in events:
        if not e.name.startswith("aten::"):
            continue
        phase = next((p for p, a, b in ranges if a <= e.time_range.start <= b), None)
        if phase is None:  # the backward on an autograd worker thread: not inside a range
            phase = "backward"
        counts[phase]["all"] += 1
        parent, nested = e.cpu_parent, False
        while parent is not None:
            if parent.name.startswith("aten::"):
                nested = True
                break
            parent = parent.cpu_parent
        if not nested:
            counts[phase]["top"] += 1
            top_ops[e.name] += 1
    counts["step"] = {k: sum(counts[p][k] for p in PHASES) for k in ("all", "top")}
    return {"calls": counts, "top_ops": top_ops.most_common(25)}


def measure(profile: str, data: str, steps: int, scene: str = TRAIN_SCENE) -> dict:
    """In this process's ``mincd_bench``: the MATR step as the methods benchmark builds it, one
    warm-up step, one profiled step, then ``steps`` timed steps (one batch each)."""
    # only the tree on PYTHONPATH: the editable install's finder would fill in the modules it lacks
    sys.meta_path[:] = [
        f
        for f in sys.meta_path
        if "editable" not in type(f).__module__.lower()
        and "editable" not in getattr(f, "__name__", "").lower()
    ]
    import torch
    from torch.profiler import ProfilerActivity, record_function
    from torch.profiler import profile as torch_profile

    import mincd_bench

    try:
        from mincd_bench.bench.running.step_timing import FULL_LOSS, build_method
    except ImportError:  # code before bench/ had its two rooms
        from mincd_bench.bench.step_timing import FULL_LOSS, build_method
    from mincd_bench.config import load_config
    from mincd_bench.data.datamodule import I2PDataModule

    try:
        from mincd_bench.optim import adam
    except ImportError:  # code before the fused Adam: the plain Adam the benchmarks used

        def adam(params, lr):
            return torch.optim.Adam(params, lr=lr)

    cfg = load_config(profile, FULL_LOSS)
    dm = I2PDataModule(cfg, data, train_scenes=[scene], seed=0, splits=("train",))
    dm.prepare_data()
    dm.setup("fit")
    model = build_method("matr", cfg, dm, Path(tempfile.mkdtemp(prefix="op-calls-")))
    dm.set_sample_transform(model.sample_transform())
    loader, batches = dm.train_dataloader(), []
    while len(batches) < steps + 2:  # a small train set is cycled
        batches += [b for _, b in zip(range(steps + 2 - len(batches)), loader, strict=False)]
    model.train()
    opt = adam(model.parameters(), lr=1e-4)

    def step(batch, phases: bool) -> float:
        ctx = record_function if phases else (lambda name: _Null())
        t = time.perf_counter()
        with ctx("phase:forward"):
            outputs = model(batch)
        with ctx("phase:losses"):
            loss = model.compute_losses(outputs, batch)["loss"]
        with ctx("phase:backward"):
            loss.backward()
        with ctx("phase:optimizer"):
            opt.step()
            opt.zero_grad()
        return time.perf_counter() - t

    step(batches[0], False)  # warm-up: allocators, caches
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        step(batches[1], True)
    counted = _count(prof)
    times = [step(b, False) for b in batches[2:]]
    return {
        **counted,
        "step_s": times,
        "code": str(Path(mincd_bench.__file__).resolve().parent.parent),
        "threads": torch.get_num_threads(),
        "points_in_batch": int(batches[1].points[0].shape[0]),
    }


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def unpack(rev: str, into: Path) -> Path:
    """The tree of git revision ``rev`` unpacked into ``into`` (read-only use of the repository)."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", rev], capture_output=True, check=True
    ).stdout
    tar = into / "tree.tar"
    tar.write_bytes(archive)
    with tarfile.open(tar) as t:
        t.extractall(into / "tree", filter="data")
    tar.unlink()
    return into / "tree"


def prepared_data(data: str, profile: str, scene: str = TRAIN_SCENE) -> str:
    """The prepared folder of ``data`` that both versions read, rendered and prepared by this
    checkout (the train scene only): the other version's code gets the folder, never the name of
    a stand-in, so its own stand-in spec cannot re-render or re-prepare the shared data root."""
    from mincd_bench.config import load_config
    from mincd_bench.data.datamodule import I2PDataModule

    dm = I2PDataModule(load_config(profile), data, train_scenes=[scene], seed=0, splits=("train",))
    return str(dm.resolved.root)


def child(tree: Path, args, data: str, data_home: Path) -> dict:
    """One measurement in a subprocess of ``tree``'s code on the prepared folder ``data``; a
    stand-in that code would render goes to ``data_home`` (a scratch folder)."""
    env = {
        **os.environ,
        "PYTHONPATH": str(tree),
        "WANDB_MODE": "offline",
        "MINCD_DATA": str(data_home),
    }
    proc = subprocess.run(
        [
            sys.executable,
            str(Path(__file__).resolve()),
            "--one",
            "--profile",
            args.profile,
            "--data",
            data,
            "--steps",
            str(args.steps),
            "--scene",
            args.scene,
        ],
        cwd=tree,
        capture_output=True,
        text=True,
        env=env,
    )
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not line:
        sys.stderr.write(proc.stderr[-4000:])
        raise SystemExit(f"error: op_calls: the step of {tree} failed")
    return json.loads(line[0][len("RESULT ") :])


def summarise(runs: dict[str, list[dict]], meta: dict) -> dict:
    out = {"meta": meta}
    for name, rs in runs.items():
        calls = rs[0]["calls"]
        if any(r["calls"] != calls for r in rs):
            meta.setdefault("notes", []).append(f"{name}: the call counts differ between rounds")
        out[name] = {
            "calls": calls,
            "top_ops": rs[0]["top_ops"],
            "step_s_median": statistics.median(t for r in rs for t in r["step_s"]),
            "step_s": [r["step_s"] for r in rs],
            "points_in_batch": rs[0]["points_in_batch"],
        }
    b, a = out["before"], out["after"]
    out["ratio"] = {
        "calls_all": a["calls"]["step"]["all"] / b["calls"]["step"]["all"],
        "calls_top": a["calls"]["step"]["top"] / b["calls"]["step"]["top"],
        "step_s": a["step_s_median"] / b["step_s_median"],
        "step_s_per_round": [
            statistics.median(x) / statistics.median(y)
            for x, y in zip(a["step_s"], b["step_s"], strict=True)
        ],
    }
    return out


def markdown(out: dict) -> str:
    m, b, a, r = out["meta"], out["before"], out["after"], out["ratio"]
    lines = [
        "# ATen calls per MATR training step",
        "",
        f"Profile {m['profile']}, data {m['data']} (train scene {m.get('scene', TRAIN_SCENE)}), "
        f"{m['cpus']} CPUs, torch {m['torch']}, "
        f"{m['threads']} torch threads, load average {m['load_before']} before / {m['load_after']} "
        f"after. before = revision {m['before']}, after = this checkout; {m['rounds']} alternating "
        f"rounds of {m['steps']} timed steps each.",
        "",
        "| phase | before: all | after: all | after/before | before: top | after: top | "
        "after/before |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in (*PHASES, "step"):
        cb, ca = b["calls"][p], a["calls"][p]
        lines.append(
            f"| {p} | {cb['all']} | {ca['all']} | {ca['all'] / max(cb['all'], 1):.2f} | "
            f"{cb['top']} | {ca['top']} | {ca['top'] / max(cb['top'], 1):.2f} |"
        )
    lines += [
        "",
        f"Step time (median over every timed step): before {b['step_s_median'] * 1000:.0f} ms, "
        f"after {a['step_s_median'] * 1000:.0f} ms, after/before {r['step_s']:.2f} "
        f"(per round: {', '.join(f'{x:.2f}' for x in r['step_s_per_round'])}).",
        "",
        f"Target: ATen calls per step at most 60 % of before; all: {r['calls_all']:.0%}, top: "
        f"{r['calls_top']:.0%}.",
        "",
        "`all`: every `aten::` event (an op and the ATen ops it calls); `top`: those not inside "
        "another ATen op. The most frequent top-level ops after:",
        "",
        "| op | calls |",
        "|---|---|",
    ]
    lines += [f"| `{name}` | {n} |" for name, n in a["top_ops"][:15]]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--before", default=BEFORE, help="git revision of the code to compare with")
    ap.add_argument("--steps", type=int, default=3, help="timed steps per round")
    ap.add_argument("--scene", default=TRAIN_SCENE, help="the train scene whose pairs are stepped")
    ap.add_argument(
        "--rounds", type=int, default=3, help="alternating before/after subprocess pairs"
    )
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:  # child: the mincd_bench on PYTHONPATH
        print("RESULT " + json.dumps(measure(args.profile, args.data, args.steps, args.scene)))
        return
    import torch

    from mincd_bench.bench.reporting.records import results_dir
    from mincd_bench.bench.running.stage2 import portable

    data = prepared_data(args.data, args.profile, args.scene)
    with tempfile.TemporaryDirectory(prefix="op-calls-") as tmp:
        trees = {"before": unpack(args.before, Path(tmp)), "after": ROOT}
        scratch = Path(tmp) / "data"
        load_before = os.getloadavg()[0]
        runs = {"before": [], "after": []}
        for k in range(args.rounds):
            for name in ("before", "after") if k % 2 == 0 else ("after", "before"):
                print(f"[bench] op calls: round {k + 1}/{args.rounds}, {name} ...", flush=True)
                runs[name].append(child(trees[name], args, data, scratch))
    meta = {
        "profile": args.profile,
        "data": args.data,
        "scene": args.scene,
        "before": args.before,
        "steps": args.steps,
        "rounds": args.rounds,
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "threads": runs["after"][0]["threads"],
        "machine": platform.processor() or platform.machine(),
        "load_before": round(load_before, 2),
        "load_after": round(os.getloadavg()[0], 2),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    out = portable(summarise(runs, meta))  # no machine's paths in the record
    folder = results_dir() / "bench"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "op_calls.json").write_text(json.dumps(out, indent=2) + "\n")
    (folder / "op_calls.md").write_text(markdown(out))
    print(
        f"[bench] calls per step {out['before']['calls']['step']['all']} -> "
        f"{out['after']['calls']['step']['all']} ({out['ratio']['calls_all']:.0%}); step "
        f"{out['ratio']['step_s']:.2f}x; wrote {folder / 'op_calls.md'}"
    )


if __name__ == "__main__":
    main()
