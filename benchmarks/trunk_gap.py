"""The trunk on the rooms it trained on vs the rooms held out -> results/bench/trunk_gap.json and
.md.

Issue 11: the trunk's validation IR (held-out pretraining rooms) rose to ~0.06 and then stayed
there while its train loss kept falling. Is that too few steps or too few rooms? This scores a
trunk (``results/trunk/matr-<profile>.pt`` or ``--trunk`` files, no fine-tuning) the way the
pretraining validates (DESIGN 7's protocol, RANSAC included) on two sets of the pretraining data:

- *train rooms*: ``--per-room`` pairs of each training room (evenly spread; no augmentation,
  the fixed point subset of a test pair), views the trunk has trained on; with ``--train-group
  NAME=REGEX`` (repeatable) one set per group instead, the training rooms whose scene name matches
  REGEX (the pretraining set grew from rooms r0-r4 to r0-r14 at step 24000 and to r0-r29 at step
  46800: ``r0-r3='-r[0-3]$'``, ``r5-r14='-r([5-9]|1[0-4])$'`` and ``r15-r29='-r(1[5-9]|2[0-9])$'``
  score an older trunk on training rooms it never saw; with ``--set pretrain.rooms=A-B`` only that
  block's rooms are train rooms, and only they and the held-out rooms are rendered);
- *held-out rooms*: the validation pairs, ``pretrain.val_pairs_per_room`` of each held-out room
  (``--set pretrain.val_pairs_per_room=1000``: every pair of the held-out rooms, 152 at the
  default).

A wide gap says the trunk fits its training rooms and more rooms, not more steps, would lift the
held-out figures. Nothing is trained; 2.8 min for two trunks and two groups on the 150-room set, 4.9
min for two trunks and three groups on the 300-room one, at the cpu profile on 2 cores (the data set
up once).

Usage: python benchmarks/trunk_gap.py [--trunk FILE ...] [--data synthetic-pretrain] [--profile cpu]
       [--per-room 1] [--train-group NAME=REGEX ...] [--set k=v ...] [--out results/bench/trunk_gap]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
KEYS = ("IR", "PIR", "FMR", "RR@0.1")


def score(method, dataset, cfg) -> dict:
    """Mean metrics of ``method`` over ``dataset`` (per scene first, then across scenes: DESIGN
    7)."""
    import torch
    from torch.utils.data import DataLoader

    from mincd_bench.data.pairs import Collate
    from mincd_bench.metrics.protocol import RegistrationMetrics

    metric = RegistrationMetrics(
        sorted({p.scene for p in dataset.pairs}),
        cfg.eval.fmr_threshold,
        tuple(cfg.eval.rr_thresholds),
    )
    with torch.no_grad():
        for batch in DataLoader(
            dataset, batch_size=1, collate_fn=Collate(method.sample_transform())
        ):
            method._evaluate(batch, metric)
    mean = metric.compute()[1]
    return {
        "pairs": len(dataset),
        "rooms": len({p.scene for p in dataset.pairs}),
        **{k: float(mean[k]) for k in KEYS if k in mean},
    }


def parse_groups(specs: list[str]) -> dict[str, str]:
    """``--train-group`` values ``NAME=REGEX`` -> {name: regex}; a malformed one or a REGEX that
    does not compile is an InputError (one error line, before anything is loaded)."""
    from mincd_bench.errors import InputError

    groups = {}
    for spec in specs:
        name, sep, rx = spec.partition("=")
        if not (sep and name and rx):
            raise InputError("--train-group", f"expected NAME=REGEX, found {spec!r}")
        try:
            re.compile(rx)
        except re.error as err:
            raise InputError(
                "--train-group",
                f"expected a regular expression after {name}=, found {rx!r} ({err})",
            ) from err
        groups[name] = rx
    return groups


def measure(
    trunks: list[Path],
    profile: str,
    data: str,
    per_room: int,
    overrides: tuple[str, ...] = (),
    seed: int = 0,
    groups: dict[str, str] | None = None,
) -> list[dict]:
    """One row per trunk: its scores on each set (``row["sets"]`` names them in order). ``groups``:
    name -> regex on the scene name, one train set per group (default: every training room)."""
    from mincd_bench.bench.running.pretrain import PretrainDataModule, spread
    from mincd_bench.config import load_config
    from mincd_bench.data.pairs import PairDataset
    from mincd_bench.errors import InputError
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.models.trunk import load_trunk_into, read_trunk, sha256_file

    cfg = load_config(profile, list(overrides))
    cfg.train.init = "scratch"  # the weights come from each trunk below
    dm = PretrainDataModule(cfg, data, seed=seed)
    dm.prepare_data()
    dm.setup("fit")
    train = dm.datasets["train"].pairs
    chosen = {"train rooms": train}
    if groups:
        chosen = {
            f"train rooms {name}": [p for p in train if re.search(rx, p.scene)]
            for name, rx in groups.items()
        }
        for (name, rx), pairs in zip(groups.items(), chosen.values(), strict=False):
            if not pairs:
                raise InputError(
                    "--train-group", f"expected training rooms matching {name!r} ({rx}), found none"
                )
    sets = {
        **{
            name: PairDataset(spread(pairs, per_room), cfg.data, False, seed)
            for name, pairs in chosen.items()
        },
        "held-out rooms": dm.datasets["val"],
    }  # as the pretraining validates
    out = []
    for trunk in trunks:
        blob = read_trunk(trunk)
        method = MatrMethod(cfg, neighbor_limits=blob["neighbor_limits"])
        load_trunk_into(method, trunk)
        method.eval()
        row = {
            "trunk": str(trunk),
            "sha256": sha256_file(trunk)[:12],
            "steps": blob.get("steps"),
            "profile": profile,
            "data": data,
            "overrides": list(overrides),
            "sets": list(sets),
            **{name: score(method, ds, cfg) for name, ds in sets.items()},
        }
        out.append(row)
        print(
            f"[trunk_gap] step {row['steps']}: IR "
            + ", ".join(f"{n} {row[n]['IR']:.3f}" for n in sets),
            flush=True,
        )
    return out


def markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        "# The trunk on its training rooms vs the held-out rooms",
        "",
        f"Machine: {meta['cpus']} CPUs, torch {meta['torch']}, {meta['date']}. Data "
        f"`{rows[0]['data']}`, profile `{rows[0]['profile']}`, overrides {rows[0]['overrides']}; "
        f"the trunk alone (no fine-tuning), scored as the pretraining validates. Train rooms: "
        f"evenly spread pairs of the training rooms, without augmentation.",
        "",
        "| trunk step | sha256 | set | rooms | pairs | " + " | ".join(KEYS) + " |",
        "|---|---|---|---|---|" + "---|" * len(KEYS),
    ]
    for r in rows:
        for name in r["sets"]:
            s = r[name]
            lines.append(
                f"| {r['steps']} | {r['sha256']} | {name} | {s['rooms']} | {s['pairs']} | "
                + " | ".join(f"{s[k]:.3f}" for k in KEYS)
                + " |"
            )
    return "\n".join(lines + [""])


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--trunk",
        type=Path,
        action="append",
        default=None,
        help="trunk file (repeatable; default results/trunk/matr-<profile>.pt)",
    )
    ap.add_argument("--data", default="synthetic-pretrain")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--per-room", type=int, default=1, help="pairs of each training room")
    ap.add_argument(
        "--train-group",
        action="append",
        default=[],
        metavar="NAME=REGEX",
        help="a train set of the rooms whose scene name matches REGEX (repeatable)",
    )
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        help="a config override (repeatable)",
    )
    ap.add_argument("--out", type=Path, default=OUT / "trunk_gap")
    args = ap.parse_args()
    from mincd_bench.bench.reporting.measurements import bench_meta, write_bench
    from mincd_bench.errors import InputError
    from mincd_bench.models.trunk import trunk_path

    try:
        rows = measure(
            args.trunk or [trunk_path(args.profile)],
            args.profile,
            args.data,
            args.per_room,
            tuple(args.overrides),
            groups=parse_groups(args.train_group),
        )
    except InputError as e:
        raise SystemExit(f"error: {e}") from None
    meta = bench_meta()
    write_bench(args.out, {"meta": meta, "results": rows}, markdown(rows, meta), "trunk_gap")


if __name__ == "__main__":
    main()
