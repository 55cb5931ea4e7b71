"""`mincd-bench data synth`: render the synthetic datasets (7-Scenes raw layout)."""

from __future__ import annotations

from pathlib import Path

import typer

from mincd_bench.commands import scene_list
from mincd_bench.errors import InputError


def montage(path: Path, seed: int = 0, frame: int = 0) -> Path:
    """Renders frame ``frame`` of sequence 1 of every style (7-Scenes styles, then scene S1 of
    each stand-in) at 640x480 and saves a labelled colour + depth montage (matplotlib) at
    ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from mincd_bench.data.synthetic import IMAGE_SIZE, intrinsics, scene_names, scene_style
    from mincd_bench.data.synthetic.render import render
    from mincd_bench.data.synthetic.runtime import SceneRuntime
    from mincd_bench.data.synthetic.seeds import frame_rng
    from mincd_bench.data.synthetic.styles import STAND_INS, STYLES, build_scene
    from mincd_bench.data.synthetic.trajectory import trajectory

    items = [("7scenes", s) for s in scene_names("7scenes")] + [(d, "S1") for d in STAND_INS]
    cols = 5
    fig, axes = plt.subplots(4, cols, figsize=(cols * 3.2, 4 * 2.55), dpi=100)
    for i, (dataset, scene) in enumerate(items):
        style, index = scene_style(dataset, scene)
        spec = build_scene(style, seed, scene, index)
        rt = SceneRuntime(spec, IMAGE_SIZE, intrinsics(dataset, scene))
        pose = trajectory(spec, seed, 1).pose(frame)
        rgb, depth = render(rt, pose, frame_rng(seed, dataset, scene, 1, frame))
        sensor = STYLES[style].sensor
        metres = np.where(depth == sensor.invalid, np.nan, depth / 1000.0)
        row, col = 2 * (i // cols), i % cols
        label = style if dataset == "7scenes" else f"{dataset} {scene}"
        axes[row, col].imshow(rgb)
        axes[row, col].set_title(f"{label}  (fx {sensor.fx:g})", fontsize=10)
        cmap = plt.get_cmap("turbo").copy()
        cmap.set_bad("black")
        axes[row + 1, col].imshow(metres, cmap=cmap, vmin=0.3, vmax=5.0)
        axes[row + 1, col].set_title(f"depth 0.3-5 m, black = none ({sensor.invalid})", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"mincd-bench synthetic data (seed {seed}, sequence 1, frame {frame}) - rendered, not real "
        f"7-Scenes / RGB-D V2 / ScanNet / RealSense data",
        fontsize=11,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def synth(
    out: Path | None = typer.Option(
        None,
        "--out",
        help="dataset root (default data/synthetic-<dataset>; "
        "for --dataset all: the parent folder, default data/)",
    ),
    dataset: str = typer.Option(
        "7scenes",
        "--dataset",
        help="7scenes | rgbdv2-like | scannet-like | realsense-like | all | "
        "pretrain (the trunk's rooms, disjoint from all the others)",
    ),
    scenes: str | None = typer.Option(
        None, "--scenes", help="comma-separated subset, e.g. chess,office (stand-ins: S1..S7)"
    ),
    frames: int = typer.Option(
        100, "--frames", min=1, help="frames per scene, split over its sequences"
    ),
    sequences: int | None = typer.Option(
        None,
        "--sequences",
        min=1,
        help="sequences per scene (default 3 for 7scenes: 2 train + 1 test; 1 for stand-ins)",
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="same seed, same bytes"),
    workers: int = typer.Option(2, "--workers", min=1, help="render processes"),
    normals: bool = typer.Option(
        False,
        "--normals",
        help="also write each frame's exact normal map "
        "(frame-XXXXXX.normal.png), for data.image_normals=rendered",
    ),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    montage_png: Path | None = typer.Option(
        None,
        "--montage",
        help="instead: save a labelled montage of one "
        "frame per style to this PNG (e.g. docs/synthetic-montage.png)",
    ),
) -> None:
    """Render synthetic RGB-D sequences offline (resumable; frames already written are kept)."""
    from mincd_bench.data.synthetic import SYNTH_DATASETS, dataset_name, synthesize

    if montage_png is not None:
        typer.echo(f"montage -> {montage(montage_png, seed)}")
        return

    if dataset not in SYNTH_DATASETS + ("all",):
        raise InputError(
            "--dataset",
            f"expected one of {', '.join(SYNTH_DATASETS + ('all',))}, found {dataset!r}",
        )
    if out is None:
        out = Path("data") if dataset == "all" else Path("data") / dataset_name(dataset)
    summary = synthesize(
        out,
        dataset=dataset,
        scenes=scene_list(scenes),
        frames=frames,
        sequences=sequences,
        seed=seed,
        progress=not quiet,
        normals=normals,
        _workers=workers,
    )
    parts = summary["datasets"].values() if "datasets" in summary else [summary]
    for part in parts:
        typer.echo(
            f"{part['dataset']}: {len(part['frames'])} scenes x {frames} frames (sequences "
            f"{part['sequences']}) -> {part['root']}; rendered {part['rendered']}, kept "
            f"{part['skipped']}, {part['wall_s']:.1f} s"
        )
    if "datasets" in summary:
        typer.echo(f"total {summary['wall_s']:.1f} s")


def default(
    name: str = typer.Argument(
        "synthetic", help="synthetic (= synthetic-7scenes), a stand-in name, or all"
    ),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
) -> None:
    """Render and prepare an embedded default dataset exactly as runs use it (what `--data
    synthetic` reads)."""
    from mincd_bench.data.render_plan import ensure_synthetic
    from mincd_bench.data.standins import ALIASES, SYNTHETIC

    names = list(SYNTHETIC) if name == "all" else [ALIASES.get(name, name)]
    for n in names:
        if n not in SYNTHETIC:
            raise InputError(name, f"expected all, synthetic or one of: {', '.join(SYNTHETIC)}")
        typer.echo(f"{n}: {ensure_synthetic(n, progress=not quiet)}")


def register(app: typer.Typer, data_app: typer.Typer) -> None:
    data_app.command("synth")(synth)
    data_app.command("default")(default)
