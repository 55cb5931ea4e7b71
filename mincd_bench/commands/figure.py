"""`mincd-bench figure RUN...`: the chosen test pairs drawn per run from the runs' saved
correspondences."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("figure")
    def figure(
        runs: list[str] = typer.Argument(
            None,
            help="run ids (results/runs/<id>), run folders or record.json files, "
            "one panel column each",
        ),
        table: int | None = typer.Option(
            None, help="instead of RUN: the runs of a table setting (with --setting)"
        ),
        setting: str | None = typer.Option(
            None, help="the table's setting, e.g. chess for Table 1"
        ),
        profile: str = typer.Option("cpu", help="with --table: the profile its runs used"),
        data: str = typer.Option("synthetic", help="with --table: as `table --data`"),
        seed: int = typer.Option(0, min=0, help="with --table: the seed of its runs"),
        pairs: str | None = typer.Option(
            None,
            help="test pair ids, comma-separated (default: 3, one scene after "
            "another, that every run has)",
        ),
        out: Path | None = typer.Option(
            None, help="PNG to write (default: results/figures/pairs-<digest>.png)"
        ),
    ):
        """Draw each chosen test pair once per run: the image, the run's correspondences coloured
        inlier (< 5 cm) / outlier, and the fragment projected under the estimated pose (no model
        run)."""
        from mincd_bench.bench.reporting.figure import (
            FigureRun,
            default_pairs,
            default_path,
            draw_figure,
        )
        from mincd_bench.bench.reporting.records import (
            correspondences_path,
            read_record,
            resolve_run,
            results_dir,
        )
        from mincd_bench.errors import InputError
        from mincd_bench.methods import PAPER_NAMES
        from mincd_bench.metrics.correspondences import RunCorrespondences

        if (table is None) != (setting is None):
            raise InputError(
                "--table/--setting", "expected both (e.g. --table 1 --setting chess), or RUN ids"
            )
        if table is not None:
            from mincd_bench.bench.reporting.figure import table_setting_runs
            from mincd_bench.bench.reporting.plan import Environment
            from mincd_bench.commands.table import data_sources

            if runs:
                raise InputError("RUN", "expected RUN ids or --table/--setting, not both")
            chosen = table_setting_runs(
                table, setting, Environment(data_sources(data, None, None, None), profile, (seed,))
            )
        else:
            chosen = [(text, "") for text in runs or []]
        if not chosen:
            raise InputError("RUN", "expected run ids (or --table N --setting S)")
        columns = []
        for text, variant in chosen:
            folder = resolve_run(text)
            record = read_record(folder / "record.json")
            corr = RunCorrespondences.load(correspondences_path(folder))
            method = record.spec.method
            label = (
                PAPER_NAMES.get(method, method)
                + (f" [{variant}]" if variant else "")
                + (f" · trained on {'+'.join(record.spec.train)}" if record.spec.train else "")
            )
            columns.append(FigureRun(label, record.run_id, corr))
        ids = (
            [p.strip() for p in pairs.split(",") if p.strip()]
            if pairs is not None
            else default_pairs(columns)
        )
        path, _ = draw_figure(columns, ids, out or default_path(results_dir(), columns, ids))
        typer.echo(f"wrote {path} ({len(ids)} pairs x {len(columns)} runs)")
