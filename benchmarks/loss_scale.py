"""MinCD-Net's loss terms side by side -> results/bench/loss_scale.json and loss_scale.md.

Does Eq. 16's weighting (lambda_2 = 1e-4 on a *sum* of squared pixel distances, Eq. 11)
swamp the correspondence loss? Per training step of MinCD-Net with its own losses on (no warm-up),
on the same batches: the value of L_corr (MATR's coarse + fine circle losses), lambda_1 L_key and
lambda_2 L_Chamfer, and the norm of each weighted term's gradient on the shared network (every
MATR parameter; the pose head only sees L_Chamfer), one backward per term. The weights are
updated by the full loss (Adam, the profile's learning rate), so the steps follow a real start of
training from the given initialisation. Optional ``--set`` overrides compare switches (e.g.
``mincd.chamfer_normalization=mean``) on the same batches.

Slow at the paper profile on a CPU (~1 min per step with three backwards): run by hand, not by
``make bench``.

Usage: python benchmarks/loss_scale.py --data PATH [--profile paper] [--steps 4] [--set k=v ...]
       [--out results/bench/loss_scale-NAME]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
TERMS = ("L_corr", "lambda1_L_key", "lambda2_L_chamfer")


def grad_norm(term, params) -> float:
    import torch

    if not term.requires_grad:
        return 0.0
    grads = torch.autograd.grad(term, params, retain_graph=True, allow_unused=True)
    return float(torch.sqrt(sum((g.double() ** 2).sum() for g in grads if g is not None)))


def measure(profile: str, data: str, steps: int, overrides: list[str], seed: int) -> dict:
    import torch

    from mincd_bench.config import _wrap, load_config
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.data.inputs import resolve_inputs
    from mincd_bench.methods.mincd import MinCDMethod
    from mincd_bench.models.trunk import init_path, load_trunk_into
    from mincd_bench.optim import adam

    torch.manual_seed(seed)
    cfg = _wrap(
        resolve_inputs(
            load_config(profile, ["mincd.warmup_share=0.0", "data.num_workers=0", *overrides]),
            "mincd",
        )
    )  # +MinCD-Net's inputs (model.inputs), as its trainings read them
    dm = I2PDataModule(cfg, data, seed=seed)
    dm.prepare_data()
    dm.setup("fit")
    method = MinCDMethod(cfg)
    trunk = init_path(cfg)
    if (
        trunk is not None
    ):  # as a training does (train.init): the MATR weights a table's methods start from
        load_trunk_into(method, trunk)
    method.prepare(dm, cache_dir=OUT / "cache")
    dm.set_sample_transform(method.sample_transform())
    method.train()
    shared = [p for p in method.model.parameters() if p.requires_grad]
    opt = adam(method.parameters(), lr=float(cfg.train.lr))  # the training's fused Adam
    lk, lc = method.loss_weights(epoch=method.own_losses_from())
    rows = []
    it = iter(dm.train_dataloader())
    for step in range(steps):
        batch = next(it)
        t = time.perf_counter()
        outputs = method(batch)
        scores = [
            method.keypoint_state(out, batch, i, with_pose=False).scores.detach()
            for i, out in enumerate(outputs)
        ]
        losses = method.compute_losses(outputs, batch)
        terms = {
            "L_corr": losses["coarse_loss"] + losses["fine_loss"],
            "lambda1_L_key": losses["key_loss"],
            "lambda2_L_chamfer": losses["chamfer_loss"],
        }
        row = {
            "step": step,
            "pairs": list(batch.pair_id),
            "L_key": float(losses["key"]),
            "L_chamfer": float(losses["chamfer"]),
            "keypoints_2d": float(losses["keypoints_2d"]),
            "keypoints_3d": float(losses["keypoints_3d"]),
            "score_max": max(float(v.max()) for v in scores if v.numel())
            if any(v.numel() for v in scores)
            else 0.0,
        }
        for name, term in terms.items():
            row[name] = float(term.detach())
            row[f"grad_{name}"] = grad_norm(term, shared)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        row["step_s"] = time.perf_counter() - t
        rows.append(row)
        print(
            f"[loss-scale] step {step}: "
            + ", ".join(f"{k} {row[k]:.4g} (grad {row['grad_' + k]:.3g})" for k in TERMS),
            flush=True,
        )
    return {
        "profile": profile,
        "data": Path(data).name,
        "overrides": overrides,
        "init": str(cfg.train.init),
        "seed": seed,
        "lambda_key": lk,
        "score_threshold": method.score_thresholds()[0],
        "keypoint_share": method.keypoint_share(),
        "lambda_chamfer": lc,
        "image_size": list(cfg.data.image_size),
        "chamfer_reduction": str(cfg.mincd.chamfer_reduction),
        "rows": rows,
        "median": summarise(rows),
    }


def summarise(rows: list[dict]) -> dict:
    """Medians over the steps whose K_P is not empty (the others have both terms exactly 0)."""
    active = [r for r in rows if r["keypoints_3d"] > 0]
    out: dict = {"active_steps": len(active)}
    if not active:
        return out
    out.update({name: statistics.median(r[name] for r in active) for name in TERMS})
    out.update(
        {f"grad_{name}": statistics.median(r[f"grad_{name}"] for r in active) for name in TERMS}
    )
    out["chamfer_over_corr"] = statistics.median(
        r["lambda2_L_chamfer"] / r["L_corr"] for r in active
    )
    grads = [
        r["grad_lambda2_L_chamfer"] / r["grad_L_corr"]
        for r in active
        if r["grad_L_corr"] > 0 and r["grad_lambda2_L_chamfer"] > 0
    ]
    out["chamfer_over_corr_grad"] = statistics.median(grads) if grads else None
    return out


def markdown(result: dict, meta: dict) -> str:
    m = result["median"]
    lines = [
        "# MinCD-Net loss scale (benchmarks/loss_scale.py)",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. "
        f"Profile `{result['profile']}` ({result['image_size'][0]}x{result['image_size'][1]}), "
        f"data `{result['data']}`, init `{result['init']}`, overrides "
        f"{result['overrides'] or 'none'}; lambda_1 = {result['lambda_key']:g}, lambda_2 = "
        f"{result['lambda_chamfer']:g}; {len(result['rows'])} steps of MinCD-Net with its own "
        f"losses on (Adam on the full loss).",
        "",
        "| step | L_corr | lambda_1 L_key | lambda_2 L_Chamfer | L_Chamfer | 2D / 3D keypoints | "
        "max s_p | grad L_corr | grad lambda_1 L_key | grad lambda_2 L_Chamfer |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['step']} | {r['L_corr']:.3f} | {r['lambda1_L_key']:.3f} | "
            f"{r['lambda2_L_chamfer']:.4g} | {r['L_chamfer']:.4g} | {r['keypoints_2d']:.0f} / "
            f"{r['keypoints_3d']:.0f} | {r['score_max']:.3f} | {r['grad_L_corr']:.3g} | "
            f"{r['grad_lambda1_L_key']:.3g} | {r['grad_lambda2_L_chamfer']:.3g} |"
        )
    if m["active_steps"]:
        grad = m["chamfer_over_corr_grad"]
        lines += [
            "",
            f"Over the {m['active_steps']} steps with a non-empty K_P, median lambda_2 L_Chamfer / "
            f"L_corr: **{m['chamfer_over_corr']:.3g}** (value), "
            + (
                f"**{grad:.3g}** (gradient norm on the shared network; steps where the pose head's "
                f"zero-initialised last layer still blocks L_Chamfer's gradient to the features "
                "left out)."
                if grad
                else "no step with a gradient of L_Chamfer on the shared network yet."
            ),
        ]
    else:
        lines += ["", "K_P was empty at every step: L_key and L_Chamfer were exactly 0."]
    share = result.get("keypoint_share")
    lines += [
        f"K_P: the pair's best-scored {share:g} of its cloud (mincd.keypoint_share; max s_p: the "
        f"best-scored cloud point of the batch)."
        if share is not None
        else f"s_th for K_P: {result['score_threshold']:.3f} (max s_p: the best-scored cloud point "
        f"of the batch; no point at or above s_th leaves K_P empty, and L_key and L_Chamfer are "
        "then exactly 0).",
        "Gradient norms: one backward per weighted term, on every MATR parameter.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", required=True, help="a prepared dataset path or a synthetic name")
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        help="a config override (repeatable)",
    )
    ap.add_argument("--out", type=Path, default=OUT / "loss_scale")
    args = ap.parse_args()

    result = measure(args.profile, args.data, args.steps, args.overrides, args.seed)
    from mincd_bench.bench.reporting.measurements import bench_meta, write_bench

    meta = bench_meta()
    write_bench(args.out, {"meta": meta, "result": result}, markdown(result, meta), "loss-scale")


if __name__ == "__main__":
    main()
