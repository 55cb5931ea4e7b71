"""Data-loading benchmark -> results/bench/loader.json and loader.md.

Per profile (paper, cpu), on the train pairs of one scene, with MATR's per-sample preprocessing
(the KPConv neighbour pyramid) in the collate, as `run` builds the loader:

(a) pairs/s of the train DataLoader for ``data.num_workers`` 0, 1, 2, 4: the steady rate after
    each worker's first batch (worker start-up left out);
(b) the per-sample cost split in this process (``num_workers: 0``), median over ``--samples``
    samples: reading (PNG decode of image and depth, the cloud's .npy), resizing (image and depth
    to the profile's size), GT pairs (mutual nearest neighbours), sampling/augmentation (the rest of
    the sample: point subset, transform, jitter, tensors), and the pyramid: voxel levels, KD-tree
    builds, and per level its neighbour / subsampling / upsampling searches.

The split times the suite's own functions through wrappers (no copy of the pipeline), so this
script also measures an older checkout (``PYTHONPATH=<checkout>``) for a before/after figure.
``other_busy_cores`` (before and after) is the CPU time other processes used, in cores, over 2 s.

Usage: python benchmarks/loader.py [--data synthetic] [--train office] [--profiles paper,cpu]
       [--workers 0,1,2,4] [--pairs 12] [--samples 5] [--out results/bench] [--label after]
       [--threads N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

os.environ.setdefault(
    "OMP_WAIT_POLICY", "PASSIVE"
)  # before torch: idle OpenMP threads sleep (as `make`)

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
KINDS = ("neighbors", "subsampling", "upsampling")


def other_busy_cores(seconds: float = 2.0) -> float:
    """Cores' worth of CPU time used by every process but this one over ``seconds`` (Linux)."""

    def snap():
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:]]
        return sum(fields) - fields[3] - fields[4], sum(fields), time.process_time()

    try:
        busy0, total0, own0 = snap()
        time.sleep(seconds)
        busy1, total1, own1 = snap()
    except OSError:
        return float("nan")
    ticks = os.sysconf("SC_CLK_TCK")
    return max(0.0, ((busy1 - busy0) / ticks - (own1 - own0)) / seconds)


def loader_for(profile: str, data: str, train: str, workers: int, transform=None):
    from mincd_bench.config import load_config
    from mincd_bench.data.datamodule import I2PDataModule

    cfg = load_config(profile, [f"data.num_workers={workers}"])
    dm = I2PDataModule(
        cfg, data, train_scenes=[train], seed=0, splits=("train",)
    )  # renders (the stand-in) and reads only what it trains on
    dm.prepare_data()
    dm.setup("fit")
    if transform is not None:
        dm.set_sample_transform(transform)
    return cfg, dm


def pyramid_transform(profile: str, data: str, train: str, cache_dir: Path):
    from mincd_bench.methods.base import MatrMethod

    cfg, dm = loader_for(profile, data, train, 0)
    method = MatrMethod(cfg)
    method.prepare(dm, cache_dir=cache_dir)
    return method.sample_transform()


def throughput(profile: str, data: str, train: str, workers: int, pairs: int, transform) -> dict:
    """Steady pairs/s of the train loader: ``pairs`` batches after the first ``max(1, workers)``."""
    import torch

    torch.manual_seed(0)
    cfg, dm = loader_for(profile, data, train, workers, transform)
    skip = max(1, workers)
    n = min(skip + pairs, len(dm.datasets["train"]))
    loader = dm.train_dataloader()
    t_start = time.perf_counter()
    it = iter(loader)
    count = 0
    for i in range(n):
        batch = next(it)
        if i == skip - 1:
            t0 = time.perf_counter()
            first = t0 - t_start
        elif i >= skip:
            count += batch.size
    wall = time.perf_counter() - t0
    del it
    return {
        "workers": workers,
        "pairs_timed": count,
        "wall_s": wall,
        "pairs_per_s": count / wall,
        "first_batches_s": first,
        "batch_size": int(cfg.train.batch_size),
    }


@contextmanager
def timed_functions(record: dict, calls: list):
    """Wraps the loader's functions so that each call adds its seconds to ``record[stage]``;
    the pyramid's radius searches append ``(queries, support, seconds)`` to ``calls``."""
    import cv2

    from mincd_bench.data import pairs
    from mincd_bench.models import pyramid

    def timed(stage, fn):
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                record[stage] = record.get(stage, 0.0) + time.perf_counter() - t

        return wrapper

    def search(queries, tree, *args, **kwargs):
        t = time.perf_counter()
        out = original_search(queries, tree, *args, **kwargs)
        calls.append((len(queries), int(tree.n), time.perf_counter() - t))
        return out

    original_search = pyramid.radius_neighbors
    patches = [
        (pairs, "read_gray", timed("read", pairs.read_gray)),
        (pairs, "read_depth", timed("read", pairs.read_depth)),
        (pairs.PairDataset, "load_cloud", timed("read", pairs.PairDataset.load_cloud)),
        (cv2, "resize", timed("resize", cv2.resize)),
        (pairs, "resize_depth", timed("resize", pairs.resize_depth)),
        (pairs, "gt_correspondences", timed("GT pairs", pairs.gt_correspondences)),
        (pyramid, "level_points", timed("pyramid: voxel levels", pyramid.level_points)),
        (pyramid, "cKDTree", timed("pyramid: KD-tree builds", pyramid.cKDTree)),
        (pyramid, "radius_neighbors", search),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    for obj, name, fn in patches:
        setattr(obj, name, fn)
    try:
        yield
    finally:
        for obj, name, fn in saved:
            setattr(obj, name, fn)


def assign_searches(calls: list, sizes: list[int]) -> dict:
    """``{"<kind><level>": seconds}`` from the searches in build order (per level: neighbours,
    then subsampling and upsampling below the last level), checked against the level sizes."""
    order = []
    for level in range(len(sizes)):
        order.append(("neighbors", level, sizes[level], sizes[level]))
        if level + 1 < len(sizes):
            order.append(("subsampling", level, sizes[level + 1], sizes[level]))
            order.append(("upsampling", level, sizes[level], sizes[level + 1]))
    if [(q, s) for _, _, q, s in order] != [(q, s) for q, s, _ in calls]:
        raise SystemExit(
            f"unexpected pyramid searches {[(q, s) for q, s, _ in calls]} for levels {sizes}"
        )
    return {
        f"{kind}{level}": sec
        for (kind, level, _, _), (_, _, sec) in zip(order, calls, strict=False)
    }


def cost_split(profile: str, data: str, train: str, samples: int, transform) -> dict:
    """Median seconds per stage over ``samples`` train samples, in this process: a first pass
    (``cold``: frames read from disk; its first sample warms up) and a second over the same pairs
    (``warm``: the frames cached, as from the second epoch on)."""
    import torch

    try:
        from mincd_bench.processes import loader_threads
    except ImportError:  # a checkout from before the threaded searches: one thread

        def loader_threads():
            return 1

    torch.manual_seed(0)
    _, dm = loader_for(profile, data, train, 0)
    ds = dm.datasets["train"]
    n = min(samples, len(ds) - 1)
    rows = {"cold": [], "warm": []}
    for phase, indices in (("cold", range(n + 1)), ("warm", range(1, n + 1))):
        for i in indices:
            record, calls = {}, []
            with timed_functions(record, calls):
                t = time.perf_counter()
                sample = ds[i]
                record["sample"] = time.perf_counter() - t
                t = time.perf_counter()
                pyr = transform(sample).extras["pyramid"]
                record["pyramid"] = time.perf_counter() - t
            sizes = [int(p.shape[0]) for p in pyr.points]
            record.update(assign_searches(calls, sizes))
            if i:
                rows[phase].append(record)
    out = {
        "samples": n,
        "threads": loader_threads(),
        "level_points": sizes,
        "points": int(sample.points.shape[0]),
        "image": list(sample.image.shape[-2:]),
    }
    for phase, recs in rows.items():
        med = {k: statistics.median(r.get(k, 0.0) for r in recs) for k in set().union(*recs)}
        searches = {k: v for k, v in med.items() if k[:-1] in KINDS}
        stages = {
            "read": med.get("read", 0.0),
            "resize": med.get("resize", 0.0),
            "GT pairs": med["GT pairs"],
        }
        stages["sampling/augmentation"] = max(0.0, med["sample"] - sum(stages.values()))
        stages["pyramid: voxel levels"] = med["pyramid: voxel levels"]
        stages["pyramid: KD-tree builds"] = med["pyramid: KD-tree builds"]
        stages["pyramid: radius searches"] = sum(searches.values())
        stages["pyramid: rest"] = max(
            0.0,
            med["pyramid"]
            - stages["pyramid: voxel levels"]
            - stages["pyramid: KD-tree builds"]
            - stages["pyramid: radius searches"],
        )
        out[phase] = {
            "total_s": med["sample"] + med["pyramid"],
            "stages_s": stages,
            "searches_s": searches,
        }
    return out


def markdown(res: dict) -> str:
    meta = res["meta"]
    idle = "yes" if meta["idle"] else "no"
    lines = [
        "# Data loading",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, scipy "
        f"{meta['scipy']}, {meta['date']}; code "
        f"{meta['commit']}{' (' + meta['label'] + ')' if meta['label'] else ''}. Data "
        f"{meta['data']}, train scene {meta['train']}. Idle: {idle} (other processes used "
        f"{meta['other_busy_cores_before']:.2f} cores before, {meta['other_busy_cores_after']:.2f} "
        f"after).",
        "",
        "Train loader as `run` builds it (MATR's pyramid in the collate), batch 1, first epoch "
        "(frames read from disk); steady pairs/s after each worker's first batch:",
        "",
        "| profile | image | points | "
        + " | ".join(f"workers {w}" for w in meta["workers"])
        + " | in-process s/pair (cold, split below) |",
        "|---|---|---|" + "---|" * len(meta["workers"]) + "---|",
    ]
    for prof, r in res["profiles"].items():
        rates = {t["workers"]: t["pairs_per_s"] for t in r["throughput"]}
        lines.append(
            f"| {prof} | {r['split']['image'][0]}x{r['split']['image'][1]} | "
            f"{r['split']['points']} | "
            + " | ".join(f"{rates[w]:.2f}" for w in meta["workers"])
            + f" | {r['split']['cold']['total_s']:.3f} |"
        )
    lines += [
        "",
        "Cost split per sample in the main process (`num_workers: 0`), median ms; cold: the first "
        "epoch (frames read from disk), warm: the same pairs again (frames cached, as from the "
        "second epoch):",
        "",
        "| stage | "
        + " | ".join(f"{p} cold | {p} warm | share (cold)" for p in res["profiles"])
        + " |",
        "|---|" + "---|---|---|" * len(res["profiles"]),
    ]
    first = next(iter(res["profiles"].values()))["split"]
    for stage in first["cold"]["stages_s"]:
        cells = []
        for r in res["profiles"].values():
            cold, warm = r["split"]["cold"], r["split"]["warm"]
            cells.append(
                f"{1000 * cold['stages_s'][stage]:.1f} | {1000 * warm['stages_s'][stage]:.1f} | "
                f"{100 * cold['stages_s'][stage] / cold['total_s']:.0f} %"
            )
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    lines.append(
        "| **total** | "
        + " | ".join(
            f"**{1000 * r['split']['cold']['total_s']:.1f}** | "
            f"**{1000 * r['split']['warm']['total_s']:.1f}** | 100 %"
            for r in res["profiles"].values()
        )
        + " |"
    )
    lines += [
        "",
        "The pyramid's radius searches per level, ms (cold pass; level l: its points; neighbours "
        "in l, level l+1 in l, l in l+1):",
        "",
        "| profile | threads | level | points | neighbours | subsampling | upsampling |",
        "|---|---|---|---|---|---|---|",
    ]
    for prof, r in res["profiles"].items():
        s = r["split"]
        for level, n in enumerate(s["level_points"]):
            cells = [
                f"{1000 * s['cold']['searches_s'][f'{k}{level}']:.1f}"
                if f"{k}{level}" in s["cold"]["searches_s"]
                else "-"
                for k in KINDS
            ]
            lines.append(f"| {prof} | {s['threads']} | {level} | {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Workers on this machine share its CPUs with the main process; with cores to spare "
        "the rate grows about as workers / (per-pair seconds of one worker).",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--train", default="office")
    ap.add_argument("--profiles", default="paper,cpu")
    ap.add_argument("--workers", default="0,1,2,4")
    ap.add_argument(
        "--pairs", type=int, default=12, help="timed pairs per worker count (paper); cpu: 2x"
    )
    ap.add_argument(
        "--samples", type=int, default=5, help="samples of the cost split (after one warm-up)"
    )
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--label", default="", help="a note for the table (e.g. before / after)")
    ap.add_argument(
        "--threads",
        type=int,
        help="torch threads of this process (the in-process split's searches)",
    )
    args = ap.parse_args()
    from mincd_bench.processes import keep_freed_memory

    keep_freed_memory()  # as every CLI process (results/bench/allocator.md)
    import scipy
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    workers = [int(w) for w in args.workers.split(",") if w.strip()]
    busy_before = other_busy_cores()
    results = {}
    for prof in args.profiles.split(","):
        transform = pyramid_transform(prof, args.data, args.train, Path(args.out) / "cache")
        split = cost_split(prof, args.data, args.train, args.samples, transform)
        print(
            f"[bench] loader {prof}: {1000 * split['cold']['total_s']:.0f} ms per pair in-process "
            f"({1000 * split['warm']['total_s']:.0f} ms with the frames cached)",
            flush=True,
        )
        rates = []
        for w in workers:
            pairs = args.pairs * (1 if prof == "paper" else 2)
            rates.append(throughput(prof, args.data, args.train, w, pairs, transform))
            print(f"[bench]   {w} workers: {rates[-1]['pairs_per_s']:.2f} pairs/s", flush=True)
        results[prof] = {
            "neighbor_limits": transform.neighbor_limits,
            "split": split,
            "throughput": rates,
        }
    busy_after = other_busy_cores()
    try:
        from mincd_bench.bench.reporting.records import git_commit

        commit = git_commit()
    except ImportError:
        commit = "?"
    meta = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "scipy": scipy.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "data": args.data,
        "train": args.train,
        "workers": workers,
        "commit": commit,
        "label": args.label,
        "other_busy_cores_before": busy_before,
        "other_busy_cores_after": busy_after,
        "idle": bool(max(busy_before, busy_after) < 0.2),
    }
    res = {"meta": meta, "profiles": results}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "loader.json").write_text(json.dumps(res, indent=2) + "\n")
    (out / "loader.md").write_text(markdown(res))
    print(f"[bench] wrote {out / 'loader.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
