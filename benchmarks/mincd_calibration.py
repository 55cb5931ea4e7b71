"""MinCD-Net's cpu-scale calibration -> results/bench/mincd_calibration.json and .md
(docs/mincd-calibration.md).

The cpu profile keeps the paper's proportions, not its constants (DESIGN.md 9). Two of them are
measured here without a network, on the frames of a prepared dataset (the real 7-Scenes mini set):

- **K_P's share of the cloud.** Table 5: s_th = e^-0.4 keeps ~8.4K points. Against what cloud: the
  points a pair's cloud holds at the paper profile (``data.max_points`` when the fragment is
  larger), measured here per pair; ``mincd.keypoint_share`` of the cpu profile is 8.4K over that
  size.
- **The GT keypoint mask's share** (Eq. 14's overlap mask in P: visible points within tau px^2 of a
  2D keypoint K_I): at the paper profile (tau = 5 px^2, 1024 Shi-Tomasi keypoints on 480x640, up to
  30000 points), then at the cpu profile for a sweep of tau, and the cpu tau whose pooled share
  equals the paper's (the share over all points of all pairs; per-pair shares beside it).

Each pair is read as an evaluation sample (fixed point subset, no augmentation); K_I and the
distances are exactly what :class:`~mincd_bench.methods.mincd.MinCDMethod` computes in training.

Usage: python benchmarks/mincd_calibration.py --data PREPARED [--data MORE ...]
       [--splits train val test] [--out results/bench/mincd_calibration]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench" / "mincd_calibration"
TABLE5_KEYPOINTS = 8400  # Table 5: "Avg. Num" of learned 3D keypoints at s_th = e^-0.4
SWEEP_640 = (
    5.0,
    8.0,
    10.0,
    12.0,
    14.0,
    16.0,
    18.0,
    20.0,
    22.0,
    24.0,
    26.0,
    28.0,
    32.0,
    40.0,
)  # tau, px^2 at 640 wide


def pair_distances(profile: str, data: str, splits: list[str], max_pairs: int | None) -> dict:
    """Per pair at ``profile``: cloud size N, 2D keypoints M, visible points, and the squared px
    distance of every point to its nearest K_I (inf when not visible)."""
    import torch

    from mincd_bench.config import load_config
    from mincd_bench.data.pairs import PairDataset
    from mincd_bench.data.prepared import load_pairs
    from mincd_bench.losses.keypoint import keypoint_pixel_distances
    from mincd_bench.methods.mincd import detect_keypoint_pixels
    from mincd_bench.models.keypoints import KeypointDetector

    cfg = load_config(profile)
    pairs = [p for s in splits for p in load_pairs(data, s)][: max_pairs or None]
    ds = PairDataset(pairs, cfg.data, train=False, seed=0)
    detector = KeypointDetector.from_config(cfg.mincd)
    tol = float(cfg.mincd.visibility_tolerance)
    rows, d2s = [], []
    start = time.perf_counter()
    for i in range(len(ds)):
        s = ds[i]
        uv = detect_keypoint_pixels(detector, s.image_u8)
        with torch.no_grad():
            d2 = keypoint_pixel_distances(
                uv.to(s.points.dtype), s.points, s.cloud_to_camera, s.intrinsics, s.depth, tol
            )
        d2 = d2.double().numpy()
        d2s.append(d2)
        rows.append(
            {
                "pair": s.pair_id,
                "points": int(d2.size),
                "keypoints_2d": int(uv.shape[0]),
                "visible": int(np.isfinite(d2).sum()),
            }
        )
    h, w = (int(v) for v in cfg.data.image_size)
    return {
        "profile": profile,
        "image_size": [h, w],
        "max_points": int(cfg.data.max_points),
        "num_keypoints": int(cfg.mincd.num_keypoints),
        "tau_px2": float(cfg.mincd.tau_px2),
        "scale2": (w / 640.0) ** 2,
        "rows": rows,
        "d2": d2s,
        "seconds": time.perf_counter() - start,
    }


def shares(d2s: list[np.ndarray], tau: float) -> tuple[float, list[float]]:
    """(pooled share of all points in the mask ``d2 <= tau``, per-pair shares)."""
    inside = [int((d <= tau).sum()) for d in d2s]
    return sum(inside) / sum(d.size for d in d2s), [
        k / d.size for k, d in zip(inside, d2s, strict=False)
    ]


def matching_tau(d2s: list[np.ndarray], target: float) -> float:
    """The smallest tau (px^2 at the run's size) whose pooled share reaches ``target``."""
    pooled = np.sort(np.concatenate(d2s))
    k = int(np.ceil(target * pooled.size))  # points that must be inside
    return float(pooled[max(k, 1) - 1])


def dist(values: list[float]) -> dict:
    v = np.asarray(values, dtype=np.float64)
    q = np.quantile(v, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "min": float(v.min()),
        "q05": float(q[0]),
        "q25": float(q[1]),
        "q50": float(q[2]),
        "q75": float(q[3]),
        "q95": float(q[4]),
        "max": float(v.max()),
    }


def measure(data: str, splits: list[str], max_pairs: int | None) -> dict:
    paper = pair_distances("paper", data, splits, max_pairs)
    cpu = pair_distances("cpu", data, splits, max_pairs)
    paper_pooled, paper_pairs = shares(paper["d2"], paper["tau_px2"])
    n_paper = [r["points"] for r in paper["rows"]]
    out = {
        "data": Path(data).name,
        "splits": splits,
        "pairs": len(paper["rows"]),
        "keypoint_share": {
            "table5_keypoints": TABLE5_KEYPOINTS,
            "paper_points_per_pair": dist(n_paper),
            "share": TABLE5_KEYPOINTS / float(np.mean(n_paper)),
            "cpu_points_per_pair": dist([r["points"] for r in cpu["rows"]]),
        },
    }
    for name, res in (("paper", paper), ("cpu", cpu)):
        out[name] = {
            k: res[k] for k in ("image_size", "max_points", "num_keypoints", "tau_px2", "seconds")
        }
        out[name]["keypoints_2d"] = dist([r["keypoints_2d"] for r in res["rows"]])
        out[name]["visible_share"] = dist([r["visible"] / r["points"] for r in res["rows"]])
        pooled, per = shares(res["d2"], res["tau_px2"])
        out[name]["mask_share_pooled"], out[name]["mask_share_per_pair"] = pooled, dist(per)
    sweep = []
    for tau640 in SWEEP_640:
        pooled, per = shares(cpu["d2"], tau640 * cpu["scale2"])
        sweep.append(
            {
                "tau_px2_640": tau640,
                "tau_px2": tau640 * cpu["scale2"],
                "mask_share_pooled": pooled,
                "mask_share_median": float(np.median(per)),
            }
        )
    exact = matching_tau(cpu["d2"], paper_pooled)
    out["cpu_tau"] = {
        "target_share": paper_pooled,
        "paper_share_median": float(np.median(paper_pairs)),
        "tau_px2": exact,
        "tau_px2_640": exact / cpu["scale2"],
        "sweep": sweep,
    }
    return out


def markdown(results: list[dict], meta: dict) -> str:
    lines = [
        "# MinCD-Net cpu-scale calibration (benchmarks/mincd_calibration.py)",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. "
        f"No network: K_I (Shi-Tomasi, the profile's mincd settings) and each point's squared px "
        "distance to its nearest K_I under the GT pose, on evaluation samples (fixed point subset, "
        "no augmentation).",
        "",
    ]
    for r in results:
        kp = r["keypoint_share"]
        lines += [
            f"## `{r['data']}` ({', '.join(r['splits'])}: {r['pairs']} pairs)",
            "",
            "| profile | image | max_points | points / pair (median) | K_I / pair (median) | "
            "visible share (median) | tau px^2 | GT mask share (pooled) | per pair (q05 / median / "
            "q95) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name in ("paper", "cpu"):
            p = r[name]
            m = p["mask_share_per_pair"]
            lines.append(
                f"| {name} | {p['image_size'][0]}x{p['image_size'][1]} | {p['max_points']} | "
                f"{r['keypoint_share'][name + '_points_per_pair']['q50']:.0f} | "
                f"{p['keypoints_2d']['q50']:.0f} | {p['visible_share']['q50']:.3f} | "
                f"{p['tau_px2']:.4g} | {p['mask_share_pooled']:.4f} | {m['q05']:.4f} / "
                f"{m['q50']:.4f} / {m['q95']:.4f} |"
            )
        t = r["cpu_tau"]
        lines += [
            "",
            f"K_P share: Table 5's {kp['table5_keypoints']} over the paper profile's mean cloud of "
            f"{kp['paper_points_per_pair']['mean']:.0f} points = **{kp['share']:.4f}**.",
            "",
            f"cpu tau sweep (GT mask share at the cpu profile; target: the paper profile's pooled "
            f"{t['target_share']:.4f}, median per pair {t['paper_share_median']:.4f}):",
            "",
            "| tau px^2 at 640 wide | at the cpu size | pooled share | median per pair |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {s['tau_px2_640']:g} | {s['tau_px2']:.4g} | {s['mask_share_pooled']:.4f} | "
            f"{s['mask_share_median']:.4f} |"
            for s in t["sweep"]
        ]
        lines += [
            "",
            f"The cpu tau whose pooled share reaches the paper's: **{t['tau_px2']:.4g} px^2** at "
            f"the cpu size = {t['tau_px2_640']:.4g} px^2 at 640 wide.",
            "",
        ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--data", action="append", required=True, help="a prepared dataset folder (repeatable)"
    )
    ap.add_argument("--splits", nargs="+", default=["train", "val", "test"])
    ap.add_argument("--max-pairs", type=int, default=None)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    results = [measure(d, args.splits, args.max_pairs) for d in args.data]
    from mincd_bench.bench.reporting.measurements import bench_meta, write_bench

    meta = bench_meta()
    write_bench(
        args.out, {"meta": meta, "results": results}, markdown(results, meta), "mincd-calibration"
    )


if __name__ == "__main__":
    main()
