"""First-use rates -> results/bench/first_use.json and first_use.md.

The default rates of ``mincd_bench/data/rates.py`` that estimate a first render before one here
measured its own (the announcement's "about N min"), measured in this process with one thread
(what each of the two render and prepare worker processes has), as CPU seconds:

- ``build``: one scene of the 7-Scenes stand-in built (meshes, textures, ray-casting scene), per
  process;
- ``render``: one 640x480 frame of office (ray casting, shading, noise, two PNGs written);
- ``prepare``: one fragment of 25 frames at the default's 2 cm voxels, stride 5 (fuse, overlap,
  write).

``--first-step``: also times ``mincd-bench run --method matr --train office`` from nothing (a fresh
``$MINCD_DATA`` and results folder under a temporary folder) up to its first training step, then
stops it; the render and prepare phases are timed on their own.

Usage: python benchmarks/first_use.py [--frames 50] [--first-step]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
sys.path.insert(0, str(ROOT))

FIRST_STEP = """
import sys, time
t0 = time.time()
import lightning as L
import mincd_bench.bench.running.harness as train_mod
import mincd_bench.data.synthetic as synth_mod
import mincd_bench.data.prepare as prep_mod
marks = {}
def timed(name, fn):
    def run(*a, **k):
        s = time.time(); out = fn(*a, **k); marks[name] = marks.get(name, 0.0) + time.time() - s; \
return out
    return run
synth_mod.synthesize = timed("render_s", synth_mod.synthesize)
prep_mod.prepare_dataset = timed("prepare_s", prep_mod.prepare_dataset)
class Stop(L.Callback):
    def on_train_batch_end(self, trainer, *a):
        marks["first_step_s"] = time.time() - t0
        print("MARKS " + repr(marks), flush=True)
        raise SystemExit(0)
build = train_mod.build_trainer
def build_trainer(*a, **k):
    trainer = build(*a, **k); trainer.callbacks.append(Stop()); return trainer
train_mod.build_trainer = build_trainer
from mincd_bench.cli import main
sys.exit(main(["run", "--method", "matr", "--train", "office"]))
"""


def rates(frames: int) -> dict:
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.synthetic import IMAGE_SIZE, jobs

    jobs.single_threaded()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "raw"
        c0 = time.process_time()
        jobs.scene_runtime("7scenes", "office", 0, IMAGE_SIZE)
        c1 = time.process_time()
        jobs.run_job(
            jobs.RenderJob(str(root), "7scenes", "office", 0, IMAGE_SIZE, 1, tuple(range(frames)))
        )
        c2 = time.process_time()
        (root / "office" / "TrainSplit.txt").write_text("sequence1\n")
        summary = prepare_dataset(
            root, Path(tmp) / "prepared", PrepareOptions(fragment_stride=5, val_every=0, voxel=0.02)
        )
        c3 = time.process_time()
    fragments = sum(summary.fragments.values())
    return {
        "build_s_per_scene": round(c1 - c0, 3),
        "render_s_per_frame": round((c2 - c1) / frames, 4),
        "prepare_s_per_fragment": round((c3 - c2) / fragments, 4),
        "frames": frames,
        "fragments": fragments,
    }


def first_step() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "MINCD_DATA": f"{tmp}/data",
            "MINCD_RESULTS": f"{tmp}/results",
            "PYTHONPATH": str(ROOT),
        }
        start = time.time()
        proc = subprocess.run(
            [sys.executable, "-c", FIRST_STEP], cwd=ROOT, env=env, capture_output=True, text=True
        )
        wall = time.time() - start
    line = next((x for x in proc.stdout.splitlines() if x.startswith("MARKS ")), None)
    if line is None:
        raise SystemExit(
            f"the run did not reach a training step:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
        )
    marks = eval(line[6:])  # noqa: S307 - our own repr of a dict of floats
    return {**{k: round(v, 1) for k, v in marks.items()}, "wall_s": round(wall, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--first-step", action="store_true")
    args = parser.parse_args()
    out = {
        "rates": rates(args.frames),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor(),
        "measured": time.strftime("%Y-%m-%d %H:%M"),
    }
    if args.first_step:
        out["first_step"] = first_step()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "first_use.json").write_text(json.dumps(out, indent=2) + "\n")
    r = out["rates"]
    lines = [
        "# First use",
        "",
        f"Measured {out['measured']}, {out['cpu_count']} CPUs, one thread per process "
        "(CPU seconds).",
        "",
        "| what | value |",
        "|---|---|",
        f"| build a scene | {r['build_s_per_scene']} s |",
        f"| render a 640x480 frame | {r['render_s_per_frame']} s |",
        f"| prepare a fragment (2 cm) | {r['prepare_s_per_fragment']} s |",
    ]
    if "first_step" in out:
        f = out["first_step"]
        lines += [
            f"| `run --method matr --train office` from nothing: render | {f.get('render_s')} s "
            f"wall |",
            f"| ... prepare | {f.get('prepare_s')} s wall |",
            f"| ... first training step | {f['first_step_s']} s wall |",
        ]
    (OUT / "first_use.md").write_text("\n".join(lines) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
