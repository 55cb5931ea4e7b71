"""The paper's "Visualization of different methods" from saved correspondences (no model run).

One row per test pair, one panel per run (e.g. the four methods of a table setting): the pair's
grey image, the fragment projected under the pose the test estimated (blue dots), and the run's
correspondences at their pixels, coloured by the IR test of the protocol (DESIGN 7): green =
inlier (``|| T_gt p - backproject(q) || <`` the record's ``ir_threshold``, 5 cm), red = outlier,
amber = no depth at the pixel (not counted by IR). Above each panel: the method, its IR on the
pair, the number of matches and the pose's RMSE (or "pose failed").

Panels are drawn as pixels (cv2 discs without anti-aliasing, so a marker's colour is exact) and
placed unscaled on a matplotlib Agg canvas (``figimage``), which only adds the text.
:func:`panel_pixel` says where a correspondence lands in the PNG.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mincd_bench.atomic import atomic_path
from mincd_bench.errors import InputError
from mincd_bench.metrics.correspondences import PairCorrespondences, RunCorrespondences
from mincd_bench.metrics.registration import inlier_mask_at, pose_errors

INLIER = (0, 200, 0)
OUTLIER = (235, 30, 30)
NO_DEPTH = (255, 180, 0)
FRAGMENT = (40, 120, 255)
PANEL_WIDTH = 320  # px: a thumbnail is enlarged by the integer factor that comes closest
MARKER_RADIUS = 2  # px, in the panel
FRAGMENT_ALPHA = 0.55
GAP, MARGIN, ROW_LABEL, PANEL_TITLE, MIN_WIDTH = 12, 12, 24, 34, 520  # px
DEFAULT_PAIRS = 3


@dataclass
class FigureRun:
    """One column: a run's label and its saved correspondences (``ir_threshold`` from its
    record)."""

    label: str
    run_id: str
    correspondences: RunCorrespondences

    @property
    def ir_threshold(self) -> float:
        return float(self.correspondences.meta["eval"]["ir_threshold"])


def scale_of(pair: PairCorrespondences) -> int:
    """The integer enlargement of a pair's thumbnail in its panel."""
    return max(1, round(PANEL_WIDTH / pair.image.shape[1]))


def display_xy(pixels: np.ndarray, pair: PairCorrespondences) -> np.ndarray:
    """``(K, 2)`` (x, y) panel coordinates of image pixels ``(u, v)`` (pixel centres map to
    centres)."""
    h, w = pair.image_size
    th, tw = pair.image.shape
    s = scale_of(pair)
    factor = np.array([tw / w, th / h]) * s
    return (np.asarray(pixels, dtype=np.float64).reshape(-1, 2) + 0.5) * factor - 0.5


def match_classes(pair: PairCorrespondences, ir_threshold: float) -> np.ndarray:
    """``(K,)`` 0 = inlier, 1 = outlier, 2 = no depth at the pixel (as the IR of the protocol counts
    them)."""
    pts, pix, z = (
        np.asarray(a, dtype=np.float64) for a in (pair.points, pair.pixels, pair.pixel_z)
    )
    inlier = inlier_mask_at(pts, pix, z, pair.intrinsics, pair.cloud_to_camera, ir_threshold)
    return np.where(z > 0, np.where(inlier, 0, 1), 2)


def pair_summary(pair: PairCorrespondences, ir_threshold: float) -> str:
    """``IR 12.5 % of 40 · RMSE 0.031 m`` (or ``pose failed``) of the pair as its test scored it."""
    classes = match_classes(pair, ir_threshold)
    with_depth = classes < 2
    ir = float((classes[with_depth] == 0).mean()) if with_depth.any() else 0.0
    if np.all(np.isfinite(pair.estimate)):
        rmse = pose_errors(pair.estimate, pair.cloud_to_camera, pair.moments)[0]
        pose = f"RMSE {rmse:.3f} m"
    else:
        pose = "pose failed"
    return f"IR {100 * ir:.1f} % of {len(classes)} · {pose}"


def draw_panel(pair: PairCorrespondences, ir_threshold: float) -> np.ndarray:
    """``(H, W, 3)`` uint8: the enlarged grey image, the fragment under the estimate, the
    matches."""
    import cv2

    s = scale_of(pair)
    grey = np.repeat(np.repeat(pair.image, s, axis=0), s, axis=1)
    panel = np.repeat(grey[..., None], 3, axis=2).astype(np.float64)
    h, w = panel.shape[:2]
    if np.all(np.isfinite(pair.estimate)) and len(pair.preview):
        cam = pair.preview.astype(np.float64) @ pair.estimate[:3, :3].T + pair.estimate[:3, 3]
        front = cam[:, 2] > 1e-6
        uvw = cam[front] @ pair.intrinsics.T
        xy = np.rint(display_xy(uvw[:, :2] / uvw[:, 2:3], pair)).astype(np.int64)
        covered = np.zeros((h, w), dtype=bool)
        for dx in (-1, 0, 1):  # 3 x 3 px dots: visible under the matches at every scale
            for dy in (-1, 0, 1):
                x, y = xy[:, 0] + dx, xy[:, 1] + dy
                inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
                covered[y[inside], x[inside]] = True
        panel[covered] = (1 - FRAGMENT_ALPHA) * panel[covered] + FRAGMENT_ALPHA * np.array(FRAGMENT)
    panel = np.ascontiguousarray(np.clip(np.rint(panel), 0, 255).astype(np.uint8))
    classes = match_classes(pair, ir_threshold)
    xy = np.rint(display_xy(pair.pixels, pair)).astype(np.int64)
    for cls, color in ((2, NO_DEPTH), (1, OUTLIER), (0, INLIER)):  # inliers on top
        for x, y in xy[classes == cls]:
            cv2.circle(
                panel, (int(x), int(y)), MARKER_RADIUS, color, thickness=-1, lineType=cv2.LINE_8
            )
    return panel


@dataclass(frozen=True)
class Layout:
    """Where each panel lies in the figure (pixels from the top-left corner)."""

    rows: int
    cols: int
    cell_w: int
    cell_h: int
    header: int = 60  # px above the first row (title and legend)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the PNG (at least ``MIN_WIDTH`` wide, for the title and
        legend)."""
        width = max(MIN_WIDTH, 2 * MARGIN + self.cols * self.cell_w + (self.cols - 1) * GAP)
        return width, self.header + self.rows * (
            ROW_LABEL + PANEL_TITLE + self.cell_h + GAP
        ) + MARGIN - GAP

    def row_top(self, row: int) -> int:
        return self.header + row * (ROW_LABEL + PANEL_TITLE + self.cell_h + GAP)

    def origin(self, row: int, col: int) -> tuple[int, int]:
        """``(x, y)`` of a panel's top-left pixel."""
        return MARGIN + col * (self.cell_w + GAP), self.row_top(row) + ROW_LABEL + PANEL_TITLE


def panel_pixel(
    layout: Layout, row: int, col: int, pair: PairCorrespondences, pixels: np.ndarray
) -> np.ndarray:
    """``(K, 2)`` integer (x, y) PNG pixels of image pixels ``(u, v)`` of ``pair`` in panel (row,
    col)."""
    x0, y0 = layout.origin(row, col)
    return np.rint(display_xy(pixels, pair)).astype(np.int64) + np.array([x0, y0])


def default_pairs(runs: list[FigureRun], count: int = DEFAULT_PAIRS) -> list[str]:
    """``count`` pairs every run has (the first run's if none is common), one scene after
    another."""
    first = runs[0].correspondences.pairs
    common = [
        p for p in first if all(r.correspondences.pair(p.pair_id) is not None for r in runs[1:])
    ] or first
    by_scene: dict[str, list[str]] = {}
    for p in common:
        by_scene.setdefault(p.scene, []).append(p.pair_id)
    out: list[str] = []
    while len(out) < count and any(by_scene.values()):
        for ids in by_scene.values():
            if ids and len(out) < count:
                out.append(ids.pop(0))
    return out


def default_path(results: Path, runs: list[FigureRun], pair_ids: list[str]) -> Path:
    key = hashlib.sha256("\n".join([r.run_id for r in runs] + pair_ids).encode()).hexdigest()[:10]
    return results / "figures" / f"pairs-{key}.png"


def draw_figure(runs: list[FigureRun], pair_ids: list[str], path: Path) -> tuple[Path, Layout]:
    """Writes the PNG (atomically); ``(path, layout)``. A pair a run does not have gets a blank
    panel."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not runs:
        raise InputError("RUN", "expected at least one run")
    if not pair_ids:
        raise InputError("--pairs", "expected at least one pair id")
    for pid in pair_ids:
        if all(r.correspondences.pair(pid) is None for r in runs):
            known = ", ".join(p.pair_id for p in runs[0].correspondences.pairs[:5])
            raise InputError(
                f"--pairs {pid}",
                f"expected a test pair of the runs (e.g. {known}), found none of that id",
            )
    grid = [[(r.correspondences.pair(pid), r) for r in runs] for pid in pair_ids]
    panels = [
        [draw_panel(p, r.ir_threshold) if p is not None else None for p, r in row] for row in grid
    ]
    drawn = [a for row in panels for a in row if a is not None]
    layout = Layout(
        len(pair_ids), len(runs), max(a.shape[1] for a in drawn), max(a.shape[0] for a in drawn)
    )
    threshold = ", ".join(sorted({f"{100 * r.ir_threshold:g} cm" for r in runs}))
    legend, x, y = [], MARGIN, 26
    for label, color in (
        (f"■ inlier (< {threshold})", INLIER),
        ("■ outlier", OUTLIER),
        ("■ no depth (not in IR)", NO_DEPTH),
        ("■ fragment under the estimated pose", FRAGMENT),
    ):
        step = 12 + 6 * len(label)  # about 6 px a character at 8 pt
        if x > MARGIN and x + step > layout.size[0] - MARGIN:
            x, y = MARGIN, y + 15
        legend.append((x, y, label, color))
        x += step
    layout = Layout(layout.rows, layout.cols, layout.cell_w, layout.cell_h, header=y + 15 + 12)
    width, height = layout.size
    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    FigureCanvasAgg(fig)

    def text(x, y, s, **kw):  # pixels from the top-left
        fig.text(x / width, 1 - y / height, s, va="top", ha="left", **kw)

    text(MARGIN, 6, "Correspondences per run on the same test pairs", fontsize=10, weight="bold")
    for x, y, label, color in legend:
        text(x, y, label, fontsize=8, color=np.array(color) / 255)
    for i, (pid, row) in enumerate(zip(pair_ids, grid, strict=False)):
        scene = next(p.scene for p, _ in row if p is not None)
        text(
            MARGIN, layout.row_top(i) + 4, f"pair {pid} · scene {scene}", fontsize=9, weight="bold"
        )
        for j, ((pair, run), panel) in enumerate(zip(row, panels[i], strict=False)):
            x0, y0 = layout.origin(i, j)
            text(x0, y0 - PANEL_TITLE + 2, run.label, fontsize=8, weight="bold")
            if panel is None:
                text(x0, y0 + 4, "not a test pair of this run", fontsize=8, color="0.4")
                continue
            text(x0, y0 - PANEL_TITLE + 17, pair_summary(pair, run.ir_threshold), fontsize=7.5)
            fig.figimage(panel, xo=x0, yo=height - y0 - panel.shape[0], origin="upper")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(
            tmp,
            format="png",
            dpi=100,
            metadata={
                "Software": None,
                "Title": "pairs " + ", ".join(pair_ids),
                "Description": "runs " + ", ".join(r.run_id for r in runs),
            },
        )
    return path, layout


def table_setting_runs(table: int, setting: str, env) -> list[tuple[str, str]]:
    """``(run id, variant)`` of every run of ``setting`` in table ``table`` (the first seed of
    ``env``) that has a record, in the table's layout order: e.g. Table 1's ``chess`` setting gives
    its four methods and the oracle. An InputError for an unknown setting or when none has a
    record."""
    from mincd_bench.bench.reporting.plan import plan_table
    from mincd_bench.bench.reporting.specs import load_table

    spec = load_table(table)
    if setting not in spec.settings:
        raise InputError(
            f"--setting {setting}",
            f"expected a setting of table {table}: {', '.join(spec.settings)}",
        )
    out: list[tuple[str, str]] = []
    for key, run in plan_table(spec, env).runs.items():
        if (
            key.setting == setting
            and key.seed == env.seeds[0]
            and run.status == "done"
            and run.spec.run_id not in [i for i, _ in out]
        ):
            out.append((run.spec.run_id, key.variant))
    if not out:
        raise InputError(
            f"--table {table} --setting {setting}",
            f"expected runs with records (profile {env.profile}); "
            f"none has one yet (`mincd-bench table {table}`)",
        )
    return out
