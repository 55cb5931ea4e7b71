"""`mincd-bench pretrain`: train (or continue) the MATR trunk that cpu-profile trainings start
from."""

from __future__ import annotations

from pathlib import Path

import typer

from mincd_bench.commands import SET


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("pretrain")
    def pretrain_(
        steps: int | None = typer.Option(
            None,
            help="total steps to reach (over every session), "
            "rounded up to whole pretraining epochs",
        ),
        hours: float | None = typer.Option(
            None, help="this call's time budget; it stops at the last epoch boundary that fits"
        ),
        profile: str = typer.Option("cpu", help="smoke | cpu | paper | a YAML path"),
        data: str | None = typer.Option(
            None,
            help="default pretrain.data (synthetic-pretrain); or a prepared "
            "folder whose train split trains and whose test split validates",
        ),
        seed: int = typer.Option(0, min=0, max=2**31 - 1),
        set_: list[str] = SET,
        out: Path | None = typer.Option(
            None,
            help="working folder (default results/pretrain/<profile>, "
            "exporting to results/trunk/); elsewhere the trunk goes into it",
        ),
        fresh: bool = typer.Option(
            False, help="start from scratch: ignore the checkpoint and the trunk"
        ),
        quiet: bool = typer.Option(
            False, help="no progress bar (one line per pretraining epoch stays)"
        ),
    ):
        """Train the MATR trunk on the pretraining rooms; stopped at any moment, a rerun continues
        from the last epoch saved."""
        from mincd_bench.bench.running.pretrain import pretrain

        record = pretrain(
            profile, data, steps, hours, seed, tuple(set_), out, progress=not quiet, fresh=fresh
        )
        last = record["curve"][-1] if record.get("curve") else {}
        typer.echo(
            f"trunk: {record['weights']} (sha256 {record['sha256'][:12]}), step {record['steps']}, "
            f"{record['wall_hours']:.2f} h; validation IR {last.get('val_IR', float('nan')):.3f}, "
            f"PIR {last.get('val_PIR', float('nan')):.3f}"
        )
