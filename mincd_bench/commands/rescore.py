"""`mincd-bench rescore RUN`: a run's metrics again from its saved correspondences, other RANSAC
settings."""

from __future__ import annotations

from dataclasses import replace

import typer


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("rescore")
    def rescore_(
        run: str = typer.Argument(
            ..., help="a run id (results/runs/<id>), a run folder or its record.json"
        ),
        ransac_iterations: int | None = typer.Option(
            None, help="RANSAC-PnP iterations (default: the record's)"
        ),
        reprojection_px: float | None = typer.Option(
            None, help="RANSAC inlier threshold, px (default: the record's)"
        ),
        seed: int | None = typer.Option(None, help="RANSAC seed (default: the record's)"),
    ):
        """Recompute a run's metrics from its saved correspondences (no model run) with other RANSAC
        settings; writes rescored-ransac<N>-px<X>-seed<S>.json beside the record (never the
        record)."""
        from mincd_bench.bench.reporting.records import read_record, resolve_run
        from mincd_bench.bench.reporting.rescore import check_settings, rescore_run
        from mincd_bench.commands.run import print_record

        check_settings(ransac_iterations, reprojection_px, seed)
        folder = resolve_run(run)
        result, path = rescore_run(folder, ransac_iterations, reprojection_px, seed)
        s, o = result.settings, result.record_settings
        typer.echo(
            f"rescored {result.run_id}: RANSAC {s['ransac_iterations']} iterations, "
            f"{s['ransac_reprojection_px']:g} px, seed {s['ransac_seed']} (the record's: "
            f"{o['ransac_iterations']}, {o['ransac_reprojection_px']:g} px, seed "
            f"{o['ransac_seed']})"
        )
        if result.own_pose_pairs:
            typer.echo(
                f"{result.own_pose_pairs} pairs are scored with the method's own pose (RANSAC "
                f"settings do not apply to them)"
            )
        if result.carried:
            typer.echo(
                f"carried over from the record (they do not depend on RANSAC): "
                f"{', '.join(result.carried)}"
            )
        print_record(
            replace(read_record(folder / "record.json"), metrics=result.metrics, mean=result.mean)
        )
        typer.echo(f"wrote {path}")
