"""`mincd-bench convert-weights OFFICIAL.pth.tar --out our.ckpt`: official 2D3D-MATR weights -> a
trunk file."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("convert-weights")
    def convert_weights_(
        official: Path = typer.Argument(
            ..., help="an official 2D3D-MATR checkpoint (.pth.tar, vision3d layout)"
        ),
        out: Path = typer.Option(
            ..., "--out", help="the trunk file to write (use it as --set train.init=OUT)"
        ),
        profile: str = typer.Option(
            "paper", help="the profile whose MATR the weights fill (the official sizes)"
        ),
    ):
        """Rename (and check) every official tensor into our MATR; fails on any unmapped or
        mis-shaped one."""
        from mincd_bench.models.official_weights import convert_file

        summary = convert_file(official, out, profile)
        typer.echo(
            f"{out}: {summary['mapped']} of {summary['official_tensors']} official tensors mapped "
            f"onto all {summary['model_tensors']} of the model ({summary['parameters'] / 1e6:.2f} "
            f"M values); use --set train.init={out}"
        )
