"""Where the trunk's fine matches lie relative to the image border -> results/bench/border.json and
border.md.

Issue 11 (helper F): the figure showed MATR's fine matches piling up within 4 px of the image
border. For the committed trunk (``results/trunk/matr-<profile>.pt``, no fine-tuning) on held-out
pairs, per match: the distance to the nearest image edge ``min(u, v, W-1-u, H-1-v)`` (px), its IR
class (inlier / outlier / no depth, DESIGN 7), where the matched point truly projects (inside the
image or not) and where the pixel lies inside its image patch's block. Reference distributions:
the GT pixel-point pairs and the valid-depth pixels (not only a uniform spread). At the coarse
level: the share of matched image patches that touch the image border, against that share among
the GT patch pairs (min overlap > ``eval.pir_acceptance_overlap``) and among the valid patches,
with the PIR of each group.

Data: ``pretrain.val_pairs_per_room`` pairs of each held-out room of the data (their test split),
as the pretraining validates (a few dozen pairs). Nothing is trained; about 30 s for 30 pairs at
the cpu profile on one core.

Usage: python benchmarks/border.py [--data synthetic-pretrain] [--data synthetic-7scenes]
       [--profile cpu] [--set k=v ...] [--out results/bench/border]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
NEAR_PX = 4  # "within 4 px of the border": distance 0..3


def border_distance(uv: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(K,)`` px from each ``(u, v)`` pixel to the nearest image edge (0 = on the outermost
    row/column)."""
    u, v = np.asarray(uv)[:, 0], np.asarray(uv)[:, 1]
    return np.minimum(np.minimum(u, width - 1 - u), np.minimum(v, height - 1 - v))


def border_patches(scales) -> np.ndarray:
    """``(P,)`` bool: patches (level by level, row-major) in the outermost row or column of their
    level's grid."""
    out = []
    for h, w in scales:
        r, c = np.divmod(np.arange(h * w), w)
        out.append((r == 0) | (r == h - 1) | (c == 0) | (c == w - 1))
    return np.concatenate(out)


def share(mask: np.ndarray) -> float:
    return float(np.mean(mask)) if np.size(mask) else float("nan")


def measure(profile: str, data: str, overrides: list[str], seed: int = 0) -> dict:
    import torch

    from mincd_bench.bench.running.pretrain import PretrainDataModule
    from mincd_bench.config import load_config
    from mincd_bench.geometry.camera import apply_transform
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.metrics.registration import inlier_mask_at
    from mincd_bench.models.trunk import load_trunk_into, read_trunk, trunk_path

    cfg = load_config(profile, overrides)
    dm = PretrainDataModule(cfg, data, seed=seed)
    dm.prepare_data()
    dm.setup("fit")
    trunk = trunk_path(profile)
    method = MatrMethod(cfg, neighbor_limits=read_trunk(trunk)["neighbor_limits"])
    load_trunk_into(method, trunk)
    method.eval()
    dm.set_sample_transform(method.sample_transform())
    height, width = (int(x) for x in cfg.data.image_size)
    acceptance = float(cfg.eval.pir_acceptance_overlap)
    m: dict[str, list] = {k: [] for k in ("d", "cls", "outside", "du", "dv", "gt_d", "valid_d")}
    c: dict[str, list] = {
        k: []
        for k in (
            "pred_border",
            "pred_ok",
            "gt_border",
            "valid_border",
            "pred_l0",
            "gt_l0",
            "valid_l0",
        )
    }
    irs = []
    t0 = time.perf_counter()
    with torch.no_grad():
        for batch in dm.val_dataloader():
            for i, out in enumerate(method.model(batch)):
                pix = out.corr_pixels.numpy().astype(np.int64)
                pts = out.corr_points.numpy().astype(np.float64)
                depth = batch.depth[i].numpy()
                k, t = (
                    batch.intrinsics[i].numpy().astype(np.float64),
                    batch.cloud_to_camera[i].numpy().astype(np.float64),
                )
                z = depth[pix[:, 1], pix[:, 0]]
                inlier = inlier_mask_at(pts, pix, z, k, t, float(cfg.eval.ir_threshold))
                cls = np.where(z > 0, np.where(inlier, 0, 1), 2)
                cam = apply_transform(pts, t)
                with np.errstate(divide="ignore", invalid="ignore"):
                    proj = cam[:, :2] / cam[:, 2:3] * np.diag(k)[:2] + k[:2, 2]
                inside = (
                    (cam[:, 2] > 0)
                    & (proj[:, 0] >= -0.5)
                    & (proj[:, 0] < width - 0.5)
                    & (proj[:, 1] >= -0.5)
                    & (proj[:, 1] < height - 0.5)
                )
                grid = out.patch_grid
                # the level-0 block a pixel lies in (matches of coarser patches are counted by
                # level)
                bh, bw = height // grid.scales[0][0], width // grid.scales[0][1]
                m["d"].append(border_distance(pix, height, width))
                m["cls"].append(cls)
                m["outside"].append(~inside)
                m["du"].append(pix[:, 0] % bw)
                m["dv"].append(pix[:, 1] % bh)
                m["gt_d"].append(border_distance(batch.corr_pixels[i].numpy(), height, width))
                vv, uu = np.nonzero(depth > 0)
                m["valid_d"].append(border_distance(np.stack([uu, vv], 1), height, width))
                irs.append(share(inlier[z > 0]) if (z > 0).any() else 0.0)
                # coarse level
                border = border_patches(grid.scales)
                levels = grid.levels.numpy()
                n_pcd = out.pcd_feats_c.shape[0]
                gt = out.gt_overlaps
                accepted = (torch.minimum(gt.img_overlaps, gt.pcd_overlaps) > acceptance).numpy()
                gt_img = gt.img_indices.numpy()[accepted]
                gt_keys = gt_img * n_pcd + gt.pcd_indices.numpy()[accepted]
                pred_img = out.patch_corr_img.numpy()
                ok = np.isin(pred_img * n_pcd + out.patch_corr_pcd.numpy(), gt_keys)
                valid = out.img_patch_masks.numpy()
                c["pred_border"].append(border[pred_img])
                c["pred_ok"].append(ok)
                c["pred_l0"].append(levels[pred_img] == 0)
                c["gt_border"].append(border[gt_img])
                c["gt_l0"].append(levels[gt_img] == 0)
                c["valid_border"].append(border[valid])
                c["valid_l0"].append(levels[valid] == 0)
    m = {key: np.concatenate(v) for key, v in m.items()}
    c = {key: np.concatenate(v) for key, v in c.items()}
    d, cls, outside = m["d"], m["cls"], m["outside"]
    near = d < NEAR_PX
    with_depth = cls < 2
    uniform = 1.0 - (height - 2 * NEAR_PX) * (width - 2 * NEAR_PX) / (height * width)
    l0 = c["pred_l0"]
    result = {
        "profile": profile,
        "data": data,
        "overrides": overrides,
        "trunk": str(trunk.relative_to(ROOT)),
        "image_size": [height, width],
        "pairs": len(irs),
        "matches": int(len(d)),
        "seconds": time.perf_counter() - t0,
        "IR": float(np.mean(irs)),
        "near": {
            "matches": share(near),
            "uniform": uniform,
            "gt_pairs": share(m["gt_d"] < NEAR_PX),
            "valid_pixels": share(m["valid_d"] < NEAR_PX),
            "inliers": share(near[cls == 0]),
            "outliers": share(near[cls == 1]),
        },
        "ir_near": share(cls[near & with_depth] == 0),
        "ir_far": share(cls[~near & with_depth] == 0),
        "outliers_point_outside_image": {
            "near": share(outside[near & (cls == 1)]),
            "far": share(outside[~near & (cls == 1)]),
        },
        "by_border_distance": {
            "matches": np.bincount(d.astype(np.int64), minlength=8)[:8].tolist(),
            "gt_pairs": np.bincount(m["gt_d"].astype(np.int64), minlength=8)[:8].tolist(),
        },
        "by_block_offset": {
            "block": [
                height // int(cfg.model.matching.patch_scales[0][0]),
                width // int(cfg.model.matching.patch_scales[0][1]),
            ],
            "u": np.bincount(m["du"], minlength=1).tolist(),
            "v": np.bincount(m["dv"], minlength=1).tolist(),
            "ir_u": [
                share(cls[(m["du"] == k) & with_depth] == 0) for k in range(int(m["du"].max()) + 1)
            ],
            "ir_v": [
                share(cls[(m["dv"] == k) & with_depth] == 0) for k in range(int(m["dv"].max()) + 1)
            ],
        },
        "coarse_level0": {
            "border_share_matched": share(c["pred_border"][l0]),
            "border_share_gt": share(c["gt_border"][c["gt_l0"]]),
            "border_share_valid": share(c["valid_border"][c["valid_l0"]]),
            "pir_border": share(c["pred_ok"][l0 & c["pred_border"]]),
            "pir_interior": share(c["pred_ok"][l0 & ~c["pred_border"]]),
        },
    }
    return result


def pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def markdown(results: list[dict], meta: dict) -> str:
    lines = [
        "# Fine matches at the image border",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. "
        f"The committed trunk alone (no fine-tuning) on held-out pairs (the pretraining's "
        "validation choice: `pretrain.val_pairs_per_room` pairs of each held-out room). Near = "
        f"within {NEAR_PX} px of the image border (distance 0-{NEAR_PX - 1}).",
        "",
        "| data | pairs | matches | IR | near: matches | uniform | GT pairs | valid pixels | IR "
        "near | IR far | near outliers with the point outside the image | far ones |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        n = r["near"]
        o = r["outliers_point_outside_image"]
        lines.append(
            f"| {r['data']} | {r['pairs']} | {r['matches']} | {r['IR']:.3f} | {pct(n['matches'])} "
            f"| {pct(n['uniform'])} | {pct(n['gt_pairs'])} | {pct(n['valid_pixels'])} | "
            f"{r['ir_near']:.3f} | {r['ir_far']:.3f} | {pct(o['near'])} | {pct(o['far'])} |"
        )
    lines += [
        "",
        "Coarse level (level-0 image patches): share touching the image border among the matched "
        "patches, the GT patch pairs and the valid patches; PIR of the matched border / interior "
        "patches.",
        "",
        "| data | matched | GT | valid | PIR border | PIR interior |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        cl = r["coarse_level0"]
        lines.append(
            f"| {r['data']} | {pct(cl['border_share_matched'])} | {pct(cl['border_share_gt'])} | "
            f"{pct(cl['border_share_valid'])} | {cl['pir_border']:.3f} | {cl['pir_interior']:.3f} |"
        )
    lines += [
        "",
        "Matches by their pixel's offset inside its level-0 block (members: every 2nd row and "
        "column, from the block's top-left pixel), and IR there:",
        "",
    ]
    for r in results:
        b = r["by_block_offset"]
        cols = [f"{k}: {n} (IR {b['ir_u'][k]:.3f})" for k, n in enumerate(b["u"]) if n]
        rows = [f"{k}: {n} (IR {b['ir_v'][k]:.3f})" for k, n in enumerate(b["v"]) if n]
        lines += [
            f"- {r['data']}, block {b['block'][0]}x{b['block'][1]} px: column offset "
            + ", ".join(cols)
            + "; row offset "
            + ", ".join(rows)
        ]
    lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--data",
        action="append",
        default=None,
        help="a prepared dataset or synthetic name (repeatable)",
    )
    ap.add_argument("--profile", default="cpu")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        help="a config override (repeatable)",
    )
    ap.add_argument("--out", type=Path, default=OUT / "border")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    results = [
        measure(args.profile, d, args.overrides) for d in (args.data or ["synthetic-pretrain"])
    ]
    from mincd_bench.bench.reporting.measurements import bench_meta, write_bench

    meta = bench_meta()
    write_bench(args.out, {"meta": meta, "results": results}, markdown(results, meta), "border")


if __name__ == "__main__":
    main()
