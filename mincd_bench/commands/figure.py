"""`mincd-bench figure RUN...`: the chosen test pairs drawn per run from the runs' saved correspondences."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("figure")
    def figure(
        runs: list[str] = typer.Argument(..., help="run ids (results/runs/<id>), run folders or record.json files, "
                                                   "one panel column each"),
        pairs: Optional[str] = typer.Option(None, help="test pair ids, comma-separated (default: 3, one scene after "
                                                       "another, that every run has)"),
        out: Optional[Path] = typer.Option(None, help="PNG to write (default: results/figures/pairs-<digest>.png)"),
    ):
        """Draw each chosen test pair once per run: the image, the run's correspondences coloured inlier
        (< 5 cm) / outlier, and the fragment projected under the estimated pose (no model run)."""
        from mincd_bench.bench.figure import FigureRun, default_pairs, default_path, draw_figure
        from mincd_bench.bench.records import correspondences_path, read_record, resolve_run, results_dir
        from mincd_bench.methods import PAPER_NAMES
        from mincd_bench.metrics.correspondences import RunCorrespondences

        columns = []
        for text in runs:
            folder = resolve_run(text)
            record = read_record(folder / "record.json")
            corr = RunCorrespondences.load(correspondences_path(folder))
            method = record.spec.method
            label = PAPER_NAMES.get(method, method) + (f" · trained on {'+'.join(record.spec.train)}"
                                                       if record.spec.train else "")
            columns.append(FigureRun(label, record.run_id, corr))
        ids = [p.strip() for p in pairs.split(",") if p.strip()] if pairs is not None else default_pairs(columns)
        path, _ = draw_figure(columns, ids, out or default_path(results_dir(), columns, ids))
        typer.echo(f"wrote {path} ({len(ids)} pairs x {len(columns)} runs)")
