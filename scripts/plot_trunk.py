"""Plots the trunk's training curve from its record: validation IR, PIR, RR@0.1 and the training
loss per pretraining epoch, with a mark where a session restarted the lr (``pretrain.lr``)
and where it trained on other rooms.

    .venv/bin/python scripts/plot_trunk.py [--record results/trunk/matr-cpu.json]
        [--out docs/trunk-curve.png]

Reads only the record (no model, no data); matplotlib's Agg canvas, no display needed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mincd_bench.atomic import atomic_path  # noqa: E402
from mincd_bench.errors import InputError  # noqa: E402

VALIDATION = (("val_IR", "IR"), ("val_PIR", "PIR"), ("val_RR@0.1", "RR@0.1"))


def restart_steps(record: dict) -> list[int]:
    """The steps at which a session restarted the lr (its ``resumed_from`` says so)."""
    epoch_steps = int(record["epoch_steps"])
    return [
        int(s["start_epoch"]) * epoch_steps
        for s in record.get("sessions", [])
        if "lr restarted" in str(s.get("resumed_from", ""))
    ]


def room_change_steps(record: dict) -> list[int]:
    """The steps at which a session trained on other rooms than the one before it (the set grew, or
    ``pretrain.rooms`` named another block): the loss steps up there, the held-out rooms stay."""
    epoch_steps = int(record["epoch_steps"])
    out, before = [], None
    for k, s in enumerate(record.get("sessions", [])):
        rooms = ((s.get("data_spec") or {}).get("rooms"), s.get("train_rooms"))
        if k > 0 and rooms != before:
            out.append(int(s["start_epoch"]) * epoch_steps)
        before = rooms
    return out


def plot_trunk(record: dict, out: Path) -> Path:
    """Writes the curve PNG to ``out`` (atomically) and returns it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    curve = record.get("curve") or []
    if not curve:
        raise InputError("trunk record", "expected a non-empty 'curve'")
    steps = [p["step"] for p in curve]
    fig = Figure(figsize=(9, 5.6))
    FigureCanvasAgg(fig)
    top, bottom = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2, sharex=None)
    for key, label in VALIDATION:
        top.plot(steps, [p.get(key, float("nan")) for p in curve], lw=1.0, label=label)
    top.set_ylabel(f"validation ({record['val_pairs']} held-out pairs)")
    top.legend(loc="upper left", fontsize=8)
    bottom.plot(
        steps, [p.get("train_loss", float("nan")) for p in curve], lw=1.0, color="C3", label="loss"
    )
    bottom.plot(
        steps,
        [p.get("train_fine_loss", float("nan")) for p in curve],
        lw=1.0,
        color="C4",
        label="fine loss",
    )
    bottom.set_ylabel("training loss (epoch mean)")
    bottom.set_xlabel("step")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        for k, step in enumerate(restart_steps(record)):
            ax.axvline(
                step,
                color="0.5",
                lw=0.7,
                ls="--",
                label="lr restart" if k == 0 and ax is bottom else None,
            )
        for k, step in enumerate(room_change_steps(record)):
            ax.axvline(
                step,
                color="C2",
                lw=0.7,
                ls=":",
                label="other training rooms" if k == 0 and ax is bottom else None,
            )
    bottom.legend(loc="upper right", fontsize=8, ncol=2)
    fig.suptitle(
        f"MATR trunk, {record['profile']} profile on {record['data']['name']}: {record['steps']} "
        f"steps ({record['epochs']} epochs of {record['epoch_steps']}), sha256 "
        f"{record['sha256'][:12]}",
        fontsize=10,
    )
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(
            tmp, format="png", dpi=110, metadata={"Description": f"from {record['weights']} record"}
        )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", type=Path, default=ROOT / "results" / "trunk" / "matr-cpu.json")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "trunk-curve.png")
    args = parser.parse_args(argv)
    try:
        record = json.loads(args.record.read_text())
        print(plot_trunk(record, args.out))
    except (OSError, ValueError, KeyError, InputError) as err:
        print(f"error: {args.record}: expected a trunk record ({err})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
