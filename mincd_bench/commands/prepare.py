"""``mincd-bench data prepare`` and ``mincd-bench data check``."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from mincd_bench.commands import scene_list
from mincd_bench.data.summary import PrepareSummary
from mincd_bench.errors import InputError


def print_prepare_summary(summary: PrepareSummary) -> None:
    """The summary as a rich table: pairs (fragments) per scene and split, overlap, provenance."""
    from rich.console import Console
    from rich.table import Table

    splits = ("train", "val", "test")
    table = Table(title="data prepare: pairs kept (fragments considered)")
    table.add_column("scene")
    for split in splits:
        table.add_column(split, justify="right")
    for scene, cells in sorted(summary.scenes.items()):
        table.add_row(
            scene,
            *[
                f"{cells.get(s, {}).get('pairs', 0)} ({cells.get(s, {}).get('fragments', 0)})"
                for s in splits
            ],
        )
    table.add_row("[bold]all[/]", *[f"{summary.pairs[s]} ({summary.fragments[s]})" for s in splits])
    console = Console()
    console.print(table)
    ov = summary.overlap_kept
    if ov.count:
        console.print(
            f"overlap of kept pairs: min {ov.min:.3f}, median {ov.median:.3f}, max {ov.max:.3f}"
        )
    prov = summary.provenance
    params = prov.parameters
    console.print(
        f"dataset {prov.dataset} (format {prov.format}, synthetic: {prov.synthetic}); "
        f"fragments of {params['fragment_frames']} frames every {params['fragment_stride']}, "
        f"image {params['image_offset']}, overlap >= {params['overlap_threshold']}, voxel "
        f"{params['voxel']} m"
    )
    if not summary.complete:
        console.print("[yellow]incomplete: the pairs written so far are kept; rerun to continue[/]")


def print_check_report(report) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(title=f"data check: {report.root} ({report.kind}, {report.format})")
    table.add_column("what")
    table.add_column("value")
    for key, value in report.counts.items():
        table.add_row(key, str(value))
    finite = [r for r in report.residuals if not math.isnan(r)]
    if finite:
        finite.sort()
        median = (
            finite[len(finite) // 2]
            if len(finite) % 2
            else 0.5 * (finite[len(finite) // 2 - 1] + finite[len(finite) // 2])
        )
        table.add_row(
            "GT-alignment residual",
            f"median {median * 1000:.2f} mm over {len(finite)} sampled pairs "
            f"(max {finite[-1] * 1000:.2f} mm)",
        )
    table.add_row("problems", str(len(report.problems)))
    console.print(table)


def parse_reader_options(items: list[str]) -> dict:
    """``["split=all-test", "depth_scale=4000"]`` -> ``{"split": "all-test", "depth_scale": 4000}``
    (YAML values)."""
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--reader-option {item}", "expected KEY=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    @data_app.command("prepare")
    def prepare(
        src: Path = typer.Argument(
            ..., help="raw dataset folder (7-Scenes layout, RGB-D V2, ScanNet export, RGB-D folder)"
        ),
        out: Path = typer.Option(
            ..., "--out", help="output folder (prepared layout); a rerun into it resumes"
        ),
        fragment_frames: int = typer.Option(
            25, help="consecutive depth frames fused into one fragment"
        ),
        fragment_stride: int | None = typer.Option(
            None, help="frames between fragment starts (default: --fragment-frames)"
        ),
        image_offset: str = typer.Option(
            "middle", help="image frame of each fragment: middle, first, or an index"
        ),
        overlap_threshold: float | None = typer.Option(
            None, help="keep pairs with overlap >= this (default: 0.5; RGB-D V2 0.3)"
        ),
        voxel: float = typer.Option(
            0.01, help="voxel-centroid cell of the fused cloud in metres (0 = keep every point)"
        ),
        depth_tolerance: float = typer.Option(
            0.05, help="|z - depth| below this (m) counts a point as visible"
        ),
        split_by_index: float | None = typer.Option(
            None, help="first F of every sequence -> train, the rest -> test"
        ),
        val_every: int = typer.Option(
            10, help="every K-th train fragment of a sequence -> val (0 = none)"
        ),
        format: str = typer.Option(
            "auto", "--format", help="raw format: auto, 7scenes, rgbdv2, scannet, rgbd-folder"
        ),
        scenes: str | None = typer.Option(None, help="comma-separated scene names (default: all)"),
        reader_option: list[str] = typer.Option(
            [],
            "--reader-option",
            help="format-specific reader option KEY=VALUE "
            "(repeatable; e.g. split=all-test for RGB-D V2, depth_scale=4000)",
        ),
    ) -> None:
        """Fuse raw RGB-D sequences into image/point-cloud pairs (2D3D-MATR's prepared layout)."""
        from mincd_bench.data.prepare import PrepareOptions, prepare_dataset

        opts = PrepareOptions(
            fragment_frames=fragment_frames,
            fragment_stride=fragment_stride,
            image_offset=image_offset,
            overlap_threshold=overlap_threshold,
            voxel=voxel,
            depth_tolerance=depth_tolerance,
            split_by_index=split_by_index,
            val_every=val_every,
            format=format,
        )
        prepare_dataset(
            src,
            out,
            opts,
            scenes=scene_list(scenes),
            progress=True,
            on_summary=print_prepare_summary,
            reader_options=parse_reader_options(reader_option),
        )
        typer.echo(f"wrote {out}/metadata/{{train,val,test}}.pkl and {out}/summary.json")

    @data_app.command("check")
    def check(
        folder: Path = typer.Argument(..., help="raw or prepared dataset folder"),
        all_problems: bool = typer.Option(
            False, "--all", help="list every problem instead of stopping at the first"
        ),
        format: str = typer.Option(
            "auto", "--format", help="raw format (auto-detected by default)"
        ),
        residual_pairs: int = typer.Option(
            10, min=0, help="prepared data: pairs per split whose GT-alignment residual is measured"
        ),
    ) -> None:
        """Validate a dataset folder: layout, every file readable, sizes, poses rigid, intrinsics
        sane."""
        from mincd_bench.data.check import check_dataset

        report = check_dataset(
            folder, format, collect=all_problems, residual_pairs=residual_pairs, progress=True
        )
        print_check_report(report)
        if report.problems:
            for line in report.problems:
                typer.echo(line, err=True)
            raise InputError(
                folder,
                f"expected a valid dataset, found {len(report.problems)} problem(s) (listed above)",
            )
        typer.echo(f"{folder}: ok")
