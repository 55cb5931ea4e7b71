"""`mincd-bench compare --train SCENE`: every method against the MATR control on the same test
pairs."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @app.command("compare")
    def compare(
        train: str = typer.Option(
            ..., help="the train scene of Table 1's runs: chess | office | kitchen"
        ),
        methods: str | None = typer.Option(
            None,
            help="variants to compare with MATR, comma-separated (default: diffpnp,bpnp,mincd)",
        ),
        seeds: int = typer.Option(
            2, min=1, help="seeds 0..K-1 of every run (averaged per pair; the spread beside)"
        ),
        profile: str = typer.Option("cpu", help="smoke | cpu | paper | a YAML path"),
        data: str = typer.Option(
            "synthetic", help="synthetic (the stand-in) | a prepared 7-Scenes path"
        ),
        run_missing: bool = typer.Option(
            False,
            "--run-missing",
            help="train and test the runs that have no record "
            "yet (as `table` does), instead of an error",
        ),
        out: Path | None = typer.Option(
            None, help="folder of TRAIN.csv and .json (default: results/bench/comparison)"
        ),
    ):
        """Paired differences (ΔIR, ΔRR@0.05, ΔRR@0.1) of each method vs the MATR control on the
        same test pairs, with 95 % bootstrap intervals and McNemar p; writes
        results/bench/comparison/TRAIN.csv and .json."""
        from rich.console import Console

        from mincd_bench.bench.reporting.compare import compare as run_compare
        from mincd_bench.bench.reporting.compare import write_comparison
        from mincd_bench.bench.reporting.plan import Environment
        from mincd_bench.bench.reporting.records import writable_results_dir
        from mincd_bench.commands.table import data_sources
        from mincd_bench.config import load_config
        from mincd_bench.methods import check_method

        load_config(profile)  # a bad profile: one line, before anything else
        chosen = (
            tuple(check_method(m.strip(), "--methods") for m in methods.split(",") if m.strip())
            if methods is not None
            else None
        )
        writable_results_dir()
        env = Environment(data_sources(data, None, None, None), profile, tuple(range(seeds)))
        console = Console()
        comp = run_compare(
            train, chosen, tuple(range(seeds)), env, run_missing=run_missing, console=console
        )
        paths = write_comparison(comp, out)
        comp.print_rich(console)
        for path in paths:
            console.print(f"wrote {path}", markup=False, highlight=False, soft_wrap=True)
