"""Stage 2's validation curve: validation metrics against optimizer steps ->
results/bench/stage2_curve/<train>.{json,md}.

The comparison's stage 2 (docs/comparison.md) trains every method from the committed trunk for the
same ``stage2.steps``, validating every ``stage2.val_every`` steps. Which budget: where the
validation curve of the MATR control and of +MinCD-Net flattens, within what 2 cores can do. This
runs (or reuses: a finished training is read back, an interrupted one resumes) ``mincd-bench run
--stage2`` for each ``--methods`` on ``--train``, testing on ``--test``, and collects from each
training:

- the validation means after every interval (the CSV logger's ``val/*`` rows of every (re)start:
  IR, FMR, RR@0.1 and the selection criterion), against the optimizer step;
- the per-interval means of each loss term (``training_stats.curves`` of ``trained.json``), and for
  +MinCD-Net the share of steps whose L_key / L_Chamfer is non-zero and finite;
- where the curve flattens: the first validation whose IR is within ``--flat`` of the best IR of the
  curve (and every later one too), printed beside the last interval's gain.

The runs are the comparison's own trainings when ``--set`` is empty: the training folders
(``results/trainings/<train_id>``) are shared with ``mincd-bench run --stage2`` and ``compare``.

Usage: python benchmarks/stage2_curve.py [--methods matr,mincd] [--train office] [--test office]
       [--profile cpu] [--seed 0] [--set k=v ...] [--flat 0.005] [--out results/bench/stage2_curve]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench" / "stage2_curve"
VAL_KEYS = ("IR", "FMR", "RR@0.1", "selection")


def validation_rows(training: Path) -> list[dict]:
    """``{"step", "epoch", <VAL_KEYS>}`` per validation of a training folder, over every logger
    version (a resume writes a new one); a step validated twice (a resume repeated it) keeps the
    last version's row."""
    by_step: dict[int, dict] = {}
    for path in sorted(
        (training / "logs").glob("version_*/metrics.csv"), key=lambda p: int(p.parent.name[8:])
    ):
        with path.open() as f:
            for row in csv.DictReader(f):
                if not row.get("val/IR"):
                    continue
                by_step[int(row["step"])] = {
                    "step": int(row["step"]),
                    "epoch": int(row["epoch"]),
                    **{k: float(row[f"val/{k}"]) for k in VAL_KEYS if row.get(f"val/{k}")},
                }
    return [by_step[s] for s in sorted(by_step)]


def flattens_at(rows: list[dict], tol: float, key: str = "IR") -> int | None:
    """The step of the first validation from which every later one is within ``tol`` of the curve's
    best ``key`` (None: no rows)."""
    values = [r.get(key, math.nan) for r in rows]
    finite = [v for v in values if v == v]
    if not finite:
        return None
    best = max(finite)
    for i, r in enumerate(rows):
        if all(v == v and v >= best - tol for v in values[i:]):
            return r["step"]
    return rows[-1]["step"]


def collect(spec, flat: float) -> dict:
    """One method's curve from its training folder and ``trained.json``."""
    from mincd_bench.bench.reporting.records import training_dir

    folder = training_dir(spec)
    done = folder / "trained.json"
    trained = (
        json.loads(done.read_text()) if done.is_file() else {}
    )  # --collect-only of a training under way
    stats = trained.get("training_stats", {})
    curves = stats.get("curves", {})
    rows = validation_rows(folder)
    out = {
        "method": spec.method,
        "train_id": spec.train_id,
        "finished": done.is_file(),
        "train_pairs": trained.get("train_pairs"),
        "val_pairs": trained.get("val_pairs"),
        "steps": trained.get("train_steps", rows[-1]["step"] if rows else 0),
        "train_s": trained.get("train_s"),
        "selection": trained.get("selection", {}),
        "validation": rows,
        "flattens_at_step": flattens_at(rows, flat),
        "loss_curves": dict(curves),
    }
    for k in (
        "mincd_losses_nonzero_share",
        "key_nonzero_share",
        "chamfer_nonzero_share",
        "keypoint_share_per_pair",
        "gt_mask_share_per_pair",
        "keypoints_3d_per_pair",
        "keypoint_rule",
        "tau_px2",
    ):
        if k in stats:
            out[k] = stats[k]
    return out


def fmt(v) -> str:
    return "-" if v is None or v != v else f"{v:.3f}"


def markdown(body: dict) -> str:
    meta, a = body["meta"], body["args"]
    lines = [
        f"# Stage-2 validation curve, train {a['train']} (benchmarks/stage2_curve.py)",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. "
        f"Profile `{a['profile']}`, seed {a['seed']}, data `{a['data']}`, overrides "
        f"{a['set'] or 'none'}. Each method from the committed trunk with its own losses on from "
        f"step 0; validation means after every interval.",
        "",
    ]
    for m in body["methods"]:
        lines += [
            (
                f"## {m['method']}: {m['steps']} steps on {m['train_pairs']} train pairs, "
                f"{m['val_pairs']} validation pairs, {m['train_s'] / 60:.1f} min of training"
                if m["finished"]
                else f"## {m['method']}: under way, validated up to step {m['steps']} (no "
                f"trained.json yet)"
            ),
            "",
            "| step | val IR | val FMR | val RR@0.1 |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['step']} | {fmt(r.get('IR'))} | {fmt(r.get('FMR'))} | {fmt(r.get('RR@0.1'))} |"
            for r in m["validation"]
        ]
        ir = [r.get("IR", math.nan) for r in m["validation"]]
        gain = ir[-1] - ir[-2] if len(ir) > 1 else None
        best = max(
            (r for r in m["validation"] if r.get("IR", math.nan) == r.get("IR", math.nan)),
            key=lambda r: r["IR"],
            default=None,
        )
        lines += [
            "",
            f"Best val IR {fmt(best and best['IR'])} at step {best and best['step']}. Flattens "
            f"(every later val IR within {a['flat']} of the best) at step "
            f"**{m['flattens_at_step']}**; last interval's IR gain {fmt(gain)}. Checkpoint chosen: "
            f"epoch {m['selection'].get('epoch')} ({m['selection'].get('why')}).",
            "",
        ]
        if "mincd_losses_nonzero_share" in m:
            kp = m.get("keypoint_share_per_pair", {})
            gt = m.get("gt_mask_share_per_pair", {})
            lines += [
                f"L_key non-zero on {fmt(m['key_nonzero_share'])} of the steps, L_Chamfer on "
                f"{fmt(m['chamfer_nonzero_share'])}; K_P share of the cloud per pair median "
                f"{fmt(kp.get('q50'))} (q05 {fmt(kp.get('q05'))}, q95 {fmt(kp.get('q95'))}); GT "
                f"mask share median {fmt(gt.get('q50'))} (q05 {fmt(gt.get('q05'))}, q95 "
                f"{fmt(gt.get('q95'))}); tau {m.get('tau_px2')} px^2 at the run's size.",
                "",
            ]
        terms = [k for k in sorted(m["loss_curves"]) if k != "epoch"]
        if terms:
            lines += [
                "Per-interval means of the training terms:",
                "",
                "| interval | " + " | ".join(terms) + " |",
                "|" + "---|" * (len(terms) + 1),
            ]
            for i, e in enumerate(m["loss_curves"]["epoch"]):
                lines.append(
                    f"| {e} | " + " | ".join(fmt(m["loss_curves"][k][i]) for k in terms) + " |"
                )
            lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--methods", default="matr,mincd")
    ap.add_argument("--train", default="office")
    ap.add_argument("--test", default="office")
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="set_", action="append", default=[])
    ap.add_argument(
        "--flat", type=float, default=0.005, help="IR within this of the best counts as flat"
    )
    ap.add_argument(
        "--collect-only", action="store_true", help="read finished trainings, run nothing"
    )
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    from mincd_bench.bench.reporting.measurements import bench_meta, write_bench
    from mincd_bench.bench.reporting.records import RunSpec
    from mincd_bench.bench.running.execute import run_and_write
    from mincd_bench.commands.run import stage2_on

    overrides = tuple(args.set_) + tuple(
        stage2_on(args.profile, list(args.set_))
    )  # as `run --stage2` adds it
    specs = [
        RunSpec(
            method=m,
            train=tuple(sorted(args.train.split(","))),
            test=tuple(sorted(args.test.split(","))),
            data=args.data,
            profile=args.profile,
            seed=args.seed,
            overrides=overrides,
        )
        for m in args.methods.split(",")
    ]
    for spec in specs:
        if not args.collect_only:
            run_and_write(spec)
    body = {
        "meta": bench_meta(),
        "args": {
            "train": args.train,
            "test": args.test,
            "data": args.data,
            "profile": args.profile,
            "seed": args.seed,
            "set": list(args.set_),
            "flat": args.flat,
        },
        "methods": [collect(s, args.flat) for s in specs],
    }
    out = args.out or OUT / "+".join(sorted(args.train.split(",")))
    write_bench(out, body, markdown(body), "stage2-curve")


if __name__ == "__main__":
    main()
