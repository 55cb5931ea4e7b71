"""A PNG per rendered table: grouped bars of ours per method (or variant) and test scene, the
paper's value as a dashed outline on the same bar.

One panel per block; only IR/RR-like cells (fractions or percentages) are drawn, so a panel never
mixes units. A cell of ours without a value ("not run", "failed", "n/a") is a hatched grey outline
labelled with its status, so it never reads as a measured 0 (a 0 is a flat bar with a "0" mark).
The table's caption (data, profile, seeds, hardware, commits, initialisation: where ours come from)
is drawn under the panels and stored in the PNG's ``Description`` text chunk, so a PNG that travels
alone still says what it shows. Matplotlib's Agg canvas is used directly (no pyplot state, no
display needed).
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

from mincd_bench.atomic import atomic_path

PLOTTED_FORMATS = ("fraction3", "percent1")
MISSING_COLOR = "0.55"  # the hatched outline of a cell of ours without a value
CAPTION_WIDTH = 135  # characters per drawn caption line (at 7.5 in per panel column)


def caption_text(rt) -> str:
    """The table caption as plain text (Markdown's ``**`` and backticks dropped), one line per
    caption line."""
    return "\n".join(line.replace("**", "").replace("`", "") for line in rt.caption)


def caption_lines(rt, ncols: int = 1) -> list[str]:
    """The caption as drawn: :func:`caption_text` wrapped to the figure's width (``ncols`` panel
    columns)."""
    return [
        w
        for line in caption_text(rt).splitlines()
        for w in textwrap.wrap(line, CAPTION_WIDTH * ncols) or [""]
    ]


def _short_status(status: str) -> str:
    return {"not run": "not run", "failed": "failed", "n/a": "n/a"}.get(
        status, status or "no value"
    )


def _panel_data(rt, block):
    """``(x labels, series labels, ours[s][x], std[s][x], paper[s][x], missing[s][x])`` of one
    block, or None if empty; ``missing`` is the status of a cell of ours without a value ("" where
    it has one)."""
    cells = [
        c
        for c in rt.block_cells(block)
        if c.cell.format in PLOTTED_FORMATS and c.cell.source == "run"
    ]
    if block.method_axis == "rows":
        series_of, x_of = (lambda c: c.row_index), (lambda c: c.column_index)
        series_labels, x_labels = [r.label for r in block.rows], [c.label for c in block.columns]
    else:
        series_of, x_of = (lambda c: c.column_index), (lambda c: c.row_index)
        series_labels, x_labels = [c.label for c in block.columns], [r.label for r in block.rows]
    keep_s = sorted(
        {
            series_of(c)
            for c in cells
            if c.ours is not None or (c.paper and c.paper.value is not None)
        }
    )
    keep_x = sorted(
        {x_of(c) for c in cells if c.ours is not None or (c.paper and c.paper.value is not None)}
    )
    if not keep_s or not keep_x:
        return None
    nan = float("nan")
    ours = [[nan] * len(keep_x) for _ in keep_s]
    std = [[0.0] * len(keep_x) for _ in keep_s]
    paper = [[nan] * len(keep_x) for _ in keep_s]
    missing = [[""] * len(keep_x) for _ in keep_s]
    for c in cells:
        if series_of(c) in keep_s and x_of(c) in keep_x:
            s, x = keep_s.index(series_of(c)), keep_x.index(x_of(c))
            if c.ours is not None:
                ours[s][x], std[s][x] = c.ours, c.std or 0.0
            elif c.cell.ours:
                missing[s][x] = _short_status(c.status)
            if c.paper is not None and c.paper.value is not None:
                paper[s][x] = c.paper.value
    return (
        [x_labels[i] for i in keep_x],
        [series_labels[i] for i in keep_s],
        ours,
        std,
        paper,
        missing,
    )


def plot_table(rt, path: Path) -> Path:
    """Writes the table's PNG atomically to ``path``; a note instead of panels when nothing is
    plottable. The caption is drawn under the panels and kept in the PNG's ``Description`` text
    chunk."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = [(b, d) for b in rt.table.blocks if (d := _panel_data(rt, b)) is not None]
    ncols = 2 if len(panels) > 1 else 1
    nrows = max(1, math.ceil(len(panels) / ncols))
    caption = caption_text(rt)
    drawn = caption_lines(rt, ncols)
    caption_h = 0.3 + 0.13 * len(drawn)  # inches under the panels
    fig = Figure(figsize=(7.5 * ncols, 3.4 * nrows + 0.75 + caption_h))
    FigureCanvasAgg(fig)
    fig.suptitle(
        f"Table {rt.table.number}: {rt.table.title}\nfilled bars: ours (this suite), dashed "
        "outline: the paper's value\nhatched grey: ours without a value (not run, failed, "
        'n/a); a measured 0 is marked "0"',
        fontsize=9,
    )
    if not panels:
        ax = fig.add_subplot(1, 1, 1)
        ax.axis("off")
        ax.text(
            0.5,
            0.5,
            "nothing to plot: no IR/RR values of ours or the paper's",
            ha="center",
            va="center",
        )
    for k, (block, (xs, series, ours, std, paper, missing)) in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        width = 0.8 / len(series)
        top = max([v for row in ours + paper for v in row if not math.isnan(v)] + [1e-9])
        for s, label in enumerate(series):
            pos = [x - 0.4 + width * (s + 0.5) for x in range(len(xs))]
            color = f"C{s % 10}"
            ax.bar(
                pos,
                [0 if math.isnan(v) else v for v in ours[s]],
                width,
                color=color,
                alpha=0.8,
                label=label,
                yerr=std[s] if any(std[s]) else None,
                error_kw={"elinewidth": 0.8},
            )
            ax.bar(
                pos,
                [0 if math.isnan(v) else v for v in paper[s]],
                width,
                fill=False,
                edgecolor=color,
                linestyle="--",
                linewidth=1.0,
            )
            for x, v, why in zip(pos, ours[s], missing[s], strict=False):
                if why:  # no value of ours: a hatched grey outline with the reason, never a 0 bar
                    ax.bar(
                        [x],
                        [top * 0.3],
                        width,
                        fill=False,
                        hatch="////",
                        edgecolor=MISSING_COLOR,
                        linewidth=0.6,
                    )
                    ax.text(
                        x,
                        top * 0.32,
                        why,
                        rotation=90,
                        ha="center",
                        va="bottom",
                        fontsize=6,
                        color="0.3",
                    )
                elif v == 0:
                    ax.text(x, 0, "0", ha="center", va="bottom", fontsize=6, color=color)
        ax.set_xticks(range(len(xs)))
        ax.set_xticklabels(xs, rotation=30, ha="right", fontsize=7)
        ax.set_title(rt.heading(block), fontsize=8)
        ax.tick_params(axis="y", labelsize=7)
        ax.set_ylim(0, top * 1.35)  # head room for the legend
        ax.legend(fontsize=6, ncol=3, loc="upper center", frameon=False)
    height = fig.get_figheight()
    fig.text(
        0.01,
        0.1 / height,
        "\n".join(drawn),
        ha="left",
        va="bottom",
        fontsize=6,
        family="monospace",
        color="0.2",
    )
    fig.subplots_adjust(
        left=0.06,
        right=0.98,
        top=1 - 1.05 / height,
        bottom=(0.45 + caption_h) / height,
        hspace=0.75,
        wspace=0.15,
    )  # fixed margins: tight_layout would draw the figure a second time
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(
            tmp,
            format="png",
            dpi=100,
            metadata={
                "Software": None,
                "Title": f"Table {rt.table.number}",
                "Description": caption,
            },
        )
    return path
