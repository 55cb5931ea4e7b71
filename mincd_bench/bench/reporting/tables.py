"""Renders a planned table from run records beside the paper's numbers: CSV, Markdown, rich, PNG.

Each cell of the spec becomes a :class:`RenderedCell`: ours (mean +- std over seeds, in the
paper's printed unit), the paper's number, their difference, whether ours is the best of its
column (of its row when the methods are the columns), or why there is no value ("not run: ...",
"n/a: ...", "failed: ..."). Nothing is invented: a value is a record's metric averaged per scene
first, or a field of a benchmark file, or the difference of two such cells (a gain).

A table whose spec names a ``paired`` control (Table 1: MATR) also gets, per setting, each other
method's paired differences against that control on the same test pairs
(:mod:`mincd_bench.bench.reporting.compare`: ΔIR, ΔRR@0.05, ΔRR@0.1 with 95 % bootstrap intervals,
McNemar p, resolved or not), from the runs' saved correspondences; in the CSV as lines of block
``<setting>-paired``.

``results/tables/tableN.csv`` is long format (one line per cell, with row/column order, so it
pivots back into the paper's layout); ``tableN.md`` is the paper's layout with a line of ours under
each line of the paper's; the caption says on what data, profile, seeds, hardware and commit ours
were obtained (all from the records, so a rendering is reproducible byte for byte).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from mincd_bench.bench.reporting.baselines import Baselines, PaperValue, load_baselines, paper_value
from mincd_bench.bench.reporting.compare import PAIRED_METRICS, paired_text
from mincd_bench.bench.reporting.measurements import Measurements, load_measurements
from mincd_bench.bench.reporting.plan import Environment, RunKey, TablePlan
from mincd_bench.bench.reporting.records import RunRecord, atomic_write_text, results_dir
from mincd_bench.bench.reporting.specs import (
    DATASETS,
    FORMATS,
    Block,
    Cell,
    Item,
    TableSpec,
    format_value,
    higher_is_better,
    scene_matches,
)

CSV_FIELDS = (
    "table",
    "block",
    "row",
    "column",
    "row_index",
    "column_index",
    "method",
    "variant",
    "setting",
    "train",
    "test",
    "metric",
    "format",
    "ours",
    "ours_std",
    "ours_n",
    "paper",
    "paper_printed",
    "paper_metric",
    "diff",
    "ours_best",
    "paper_best",
    "status",
    "note",
    "ci_low",
    "ci_high",
    "mcnemar_p",
    "resolved",
)


@dataclass
class RenderedCell:
    block: Block
    row_index: int
    row: Item
    column_index: int
    column: Item
    cell: Cell
    status: str = "none"  # ok | not run | n/a | failed | none (not filled by this suite)
    raw: float | None = None  # ours in the record's unit (mean over seeds)
    ours: float | None = None  # ours in the paper's printed unit
    std: float | None = None  # printed unit; None for one seed
    n: int = 0  # seeds with a value
    note: str = ""
    paper: PaperValue | None = None
    diff: float | None = None  # ours - paper, printed unit
    best: bool = False


@dataclass
class PairedLine:
    """One method against the table's control in one setting: a
    :class:`~mincd_bench.bench.reporting.compare.Versus` on ``seeds``, or ``None`` and why
    (``note``)."""

    setting: str
    label: str
    method: str
    versus: object | None = None
    seeds: tuple[int, ...] = ()
    note: str = ""


@dataclass
class RenderedTable:
    table: TableSpec
    cells: list[RenderedCell]
    caption: list[str]
    footnotes: list[str] = field(default_factory=list)
    paired: list[PairedLine] = field(default_factory=list)

    def footnote(self, note: str) -> int:
        if note not in self.footnotes:
            self.footnotes.append(note)
        return self.footnotes.index(note) + 1

    def block_cells(self, block: Block) -> list[RenderedCell]:
        return [c for c in self.cells if c.block is block]

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_FIELDS)
        t = self.table
        for c in self.cells:
            setting = t.settings.get(c.cell.setting) if c.cell.setting else None
            scenes = "+".join(c.cell.scenes) if c.cell.scenes else "all"
            w.writerow(
                [
                    t.number,
                    c.block.id,
                    c.row.label,
                    c.column.label,
                    c.row_index,
                    c.column_index,
                    c.cell.method or "",
                    c.cell.variant or "",
                    c.cell.setting or "",
                    setting.train.describe() if setting and c.cell.method != "oracle" else "",
                    f"{DATASETS[setting.test.dataset].name} {scenes}" if setting else "",
                    c.cell.metric or "",
                    c.cell.format,
                    _num(c.ours),
                    _num(c.std),
                    c.n if c.cell.ours else "",
                    "" if c.paper is None or c.paper.value is None else _num(c.paper.value),
                    c.paper.printed if c.paper else "",
                    c.paper.metric if c.paper else "",
                    _num(c.diff),
                    int(c.best),
                    int(bool(c.paper and c.paper.bold)),
                    c.status,
                    c.note,
                    "",
                    "",
                    "",
                    "",
                ]
            )
        for i, line in enumerate(self.paired):
            setting = t.settings[line.setting]
            for j, metric in enumerate(PAIRED_METRICS):
                d = line.versus.get(metric) if line.versus is not None else None
                w.writerow(
                    [
                        t.number,
                        f"{line.setting}-paired",
                        line.label,
                        f"Δ{metric}",
                        i,
                        j,
                        line.method,
                        "",
                        line.setting,
                        setting.train.describe(),
                        f"{DATASETS[setting.test.dataset].name} all",
                        metric,
                        "fraction3",
                        _num(d.delta if d else None),
                        "",
                        len(line.seeds) if d else "",
                        "",
                        "",
                        "",
                        "",
                        0,
                        0,
                        "ok" if d else "n/a",
                        line.note
                        if not d
                        else f"vs {t.paired}, seeds {' '.join(map(str, line.seeds))}; {d.pairs} "
                        f"test pairs",
                        _num(d.ci.low if d else None),
                        _num(d.ci.high if d else None),
                        _num(d.mcnemar.p if d and d.mcnemar else None),
                        "" if not d else int(d.resolved),
                    ]
                )
        return buf.getvalue()

    def paired_rows(self) -> list[list[str]]:
        """The paired section's printed rows: setting, method, Δ [CI] per metric, McNemar p,
        resolved, seeds."""
        out = []
        for line in self.paired:
            if line.versus is None:
                out.append(
                    [line.setting, line.label]
                    + ["—"] * (len(PAIRED_METRICS) + 2)
                    + [f"n/a [{self.footnote(line.note)}]"]
                )
                continue
            v = line.versus
            cells = [" ".join(paired_text(v.get(m), scale=1.0, decimals=3)) for m in PAIRED_METRICS]
            ps = " / ".join(
                f"{v.get(m).mcnemar.p:.3f}" for m in PAIRED_METRICS if v.get(m).mcnemar is not None
            )
            resolved = ", ".join(f"Δ{m}" for m in PAIRED_METRICS if v.get(m).resolved) or "none"
            per_seed = " / ".join(f"{d:+.3f}" for _, d in v.get(PAIRED_METRICS[-1]).per_seed)
            out.append(
                [line.setting, line.label]
                + cells
                + [ps, resolved, f"{', '.join(map(str, line.seeds))} ({per_seed})"]
            )
        return out

    def paired_header(self) -> list[str]:
        rr = " / ".join(m[2:] for m in PAIRED_METRICS if m != "IR")
        return (
            ["setting", "method"]
            + [f"Δ{m} [95 % CI]" for m in PAIRED_METRICS]
            + [f"McNemar p {rr}", "resolved", f"seeds (Δ{PAIRED_METRICS[-1]} per seed)"]
        )

    def paired_title(self) -> str:
        from mincd_bench.methods import PAPER_NAMES

        return (
            f"Paired differences vs {PAPER_NAMES.get(self.table.paired, self.table.paired)} on the "
            f"same test pairs (every test scene; seeds averaged per pair; 95 % paired bootstrap "
            "interval; exact McNemar p; resolved = the interval excludes 0)"
        )

    def lines(self, block: Block) -> list[tuple[str, list[RenderedCell], str]]:
        """``(label, cells, kind)`` per printed line of a block: the paper's line, then ours, per
        row."""
        out = []
        for i, row in enumerate(block.rows):
            cells = [c for c in self.block_cells(block) if c.row_index == i]
            if any(c.paper is not None for c in cells):
                out.append((f"{row.label} · paper", cells, "paper"))
            if any(c.cell.ours for c in cells):
                out.append((f"{row.label} · ours", cells, "ours"))
        return out

    def segments(self, c: RenderedCell, kind: str) -> list[tuple[str, bool]]:
        """A cell's text as ``(text, bold)`` pieces (Markdown and rich render the bold
        differently)."""
        if kind == "paper":
            if c.paper is None:
                return [("—", False)]
            return [(c.paper.printed, c.paper.bold)]
        if c.status == "ok":
            core = _text(c.ours, c.cell.format)
            if c.std is not None:
                core += f" ± {format_value(c.std, c.cell.format)}"
            pieces = [(core, c.best)]
            if c.diff is not None:
                pieces.append((f" ({format_value(c.diff, c.cell.format, signed=True)})", False))
            return pieces
        if c.status == "none":
            return [("—", False)]
        return [(f"{c.status} [{self.footnote(c.note)}]", False)]

    def heading(self, block: Block) -> str:
        setting = (
            self.table.settings.get(block.cell.get("setting"))
            if block.cell.get("setting")
            else None
        )
        where = (
            f" — train {setting.train.describe()} → test {setting.test.describe()}"
            if setting
            else ""
        )
        return f"{block.id}{where}"

    def to_markdown(self) -> str:
        t = self.table
        out = [f"# Table {t.number} — {t.title}", ""]
        out += self.caption + [""]
        if t.paper_caption:
            out += [f"> Paper ({t.label}): {t.paper_caption}", ""]
        for block in t.blocks:
            out += [f"### {self.heading(block)}", ""]
            out.append(
                "| " + " | ".join([block.corner or " "] + [c.label for c in block.columns]) + " |"
            )
            out.append("|" + "|".join([":---"] + ["---:"] * len(block.columns)) + "|")
            for label, cells, kind in self.lines(block):
                texts = [
                    "".join(
                        f"**{s}**" if b and s not in ("", "—") else s
                        for s, b in self.segments(c, kind)
                    )
                    for c in cells
                ]
                out.append("| " + " | ".join([label] + texts) + " |")
            out.append("")
        if self.paired:
            header = self.paired_header()
            out += [
                f"### {self.paired_title()}",
                "",
                "| " + " | ".join(header) + " |",
                "|" + "|".join([":---", ":---"] + ["---:"] * (len(header) - 2)) + "|",
            ]
            out += ["| " + " | ".join(row) + " |" for row in self.paired_rows()] + [""]
        if self.footnotes:
            out += (
                ["Notes:", ""]
                + [f"[{k}] {note}  " for k, note in enumerate(self.footnotes, start=1)]
                + [""]
            )
        return "\n".join(out)

    def print_rich(self, console) -> None:
        from rich.table import Table
        from rich.text import Text

        t = self.table
        console.print(Text(f"Table {t.number} — {t.title}", style="bold"))
        for block in t.blocks:
            rt = Table(title=self.heading(block), title_justify="left", show_lines=False)
            rt.add_column(block.corner or "")
            for c in block.columns:
                rt.add_column(c.label, justify="right")
            for label, cells, kind in self.lines(block):
                texts = []
                for c in cells:
                    text = Text()
                    for s, b in self.segments(c, kind):
                        text.append(s, style="bold" if b else ("dim" if kind == "paper" else None))
                    texts.append(text)
                rt.add_row(Text(label, style="dim" if kind == "paper" else None), *texts)
            console.print(rt)
        if self.paired:
            rt = Table(title=self.paired_title(), title_justify="left", show_lines=False)
            for k, h in enumerate(self.paired_header()):
                rt.add_column(h, justify="left" if k < 2 else "right")
            for row in self.paired_rows():
                rt.add_row(*[Text(x) for x in row])
            console.print(rt)
        for k, note in enumerate(self.footnotes, start=1):
            console.print(Text(f"[{k}] {note}"))
        for line in self.caption:
            console.print(Text(line.replace("**", "").replace("`", "")))


def _num(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return f"{v:.6g}"


def _text(value: float | None, fmt: str) -> str:
    if fmt == "gain_pp1" and value is not None:
        return f"{'↑' if value >= 0 else '↓'} {format_value(abs(value), fmt)}%"
    return format_value(value, fmt) + FORMATS[fmt].suffix


def record_value(record: RunRecord, cell: Cell) -> tuple[float | None, str]:
    """A record's metric averaged over the cell's scenes (per scene first); or ``(None, why)``."""
    metrics = record.metrics
    if not metrics:
        return None, "n/a: the record has no test scenes"
    values = []
    for s in cell.scenes or tuple(metrics):
        key = s if s in metrics else next((k for k in metrics if scene_matches(s, k)), None)
        if key is None:
            return (
                None,
                f"n/a: scene `{s}` is not in the record (it has {', '.join(sorted(metrics))})",
            )
        if cell.metric not in metrics[key]:
            return None, f"n/a: the record has no `{cell.metric}`"
        v = metrics[key][cell.metric]
        if v is not None and not math.isnan(float(v)):
            values.append(float(v))
    if not values:
        return None, f"n/a: `{cell.metric}` is undefined (NaN) in every test scene"
    return sum(values) / len(values), ""


def _seed_values(
    plan: TablePlan, env: Environment, cell: Cell, records, failures
) -> tuple[list[float], list[str]]:
    values, reasons = [], []
    for seed in env.seeds:
        run = plan.runs[RunKey(cell.method, cell.setting, cell.variant or "", seed)]
        if run.status == "blocked":
            reasons.append(f"not run: {run.reason}")
            continue
        record = records.get(run.spec.run_id)
        if record is not None:
            v, why = record_value(record, cell)
            if why:
                reasons.append(why)
            else:
                values.append(v)
        elif run.spec.run_id in failures:
            reasons.append(f"failed: {failures[run.spec.run_id]}")
        else:
            reasons.append(
                f"not run: no record yet (`mincd-bench table {plan.table.number}` runs it)"
            )
    return values, reasons


def _fill_run(rc: RenderedCell, plan, env, records, failures) -> None:
    values, reasons = _seed_values(plan, env, rc.cell, records, failures)
    reasons.sort(
        key=lambda r: {"failed": 0, "n/a": 1}.get(r.split(":", 1)[0], 2)
    )  # the most telling first
    scale = FORMATS[rc.cell.format].scale
    if values:
        rc.status, rc.n = "ok", len(values)
        rc.raw = sum(values) / len(values)
        rc.ours = rc.raw * scale
        if len(values) > 1:
            var = sum((v - rc.raw) ** 2 for v in values) / (len(values) - 1)
            rc.std = math.sqrt(var) * scale
        if reasons:
            rc.note = f"{len(values)} of {len(env.seeds)} seeds; {reasons[0]}"
    else:
        rc.status = reasons[0].split(":", 1)[0]
        rc.note = reasons[0]


def _fill_bench(rc: RenderedCell, env: Environment, measurements: Measurements) -> None:
    method = rc.cell.method
    entry = measurements.get((method, env.profile))
    if entry is None:
        rc.status = "not run"
        rc.note = (
            f"not run: run `make bench` (no entry for `{method}`, profile `{env.profile}` in "
            f"results/bench/*.json)"
        )
        return
    value = entry.get(rc.cell.bench)
    if not isinstance(value, (int, float)):
        rc.status, rc.note = (
            "n/a",
            f"n/a: results/bench/{entry['file']} has no `{rc.cell.bench}` for `{method}`",
        )
        return
    rc.status, rc.n = "ok", 1
    rc.raw = float(value)
    rc.ours = rc.raw * FORMATS[rc.cell.format].scale


def _fill_gain(rc: RenderedCell, row_cells: list[RenderedCell]) -> None:
    by_label = {c.column.label: c for c in row_cells}
    a, b = by_label[rc.cell.of[0]], by_label[rc.cell.of[1]]
    if a.status == "ok" and b.status == "ok":
        rc.status, rc.n = "ok", min(a.n, b.n)
        rc.raw = a.raw - b.raw
        rc.ours = rc.raw * FORMATS[rc.cell.format].scale
    else:
        missing = a if a.status != "ok" else b
        rc.status, rc.note = missing.status, missing.note


def _mark_best(rt: RenderedTable) -> None:
    for block in rt.table.blocks:
        cells = rt.block_cells(block)
        axis = (
            (lambda c: c.column_index) if block.method_axis == "rows" else (lambda c: c.row_index)
        )
        for line in sorted({axis(c) for c in cells}):
            group = [
                c
                for c in cells
                if axis(c) == line
                and c.status == "ok"
                and c.ours is not None
                and not c.cell.reference
                and c.cell.source != "gain"
            ]
            if len(group) < 2:
                continue
            direction = higher_is_better(group[0].cell.metric or "")
            if direction is None or any(
                higher_is_better(c.cell.metric or "") != direction for c in group
            ):
                continue
            values = [c.ours for c in group]
            best = max(values) if direction else min(values)
            tol = 1e-12 * max(1.0, abs(best))
            if all(abs(v - best) <= tol for v in values):
                continue  # every method of ours ties (e.g. all RR 0): no best to show
            for c in group:
                c.best = abs(c.ours - best) <= tol


def _hardware(h: dict) -> str:
    device = h.get("gpu") or f"CPU ({h.get('cpu_count', '?')} cores)"
    return f"{device}, torch {h.get('torch', '?')}"


def caption(
    plan: TablePlan, env: Environment, used: list[RunRecord], measurements_used: list[dict]
) -> list[str]:
    """The caption: data, profile, seeds, hardware and commits of ours, where the paper's numbers
    come from."""
    t = plan.table
    data = "; ".join(env.sources.describe(d) for d in t.datasets())
    seeds = ", ".join(str(s) for s in env.seeds)
    seeds_text = (
        f"seed {seeds}" if len(env.seeds) == 1 else f"seeds {seeds} (mean ± std over seeds)"
    )
    hardware = sorted({_hardware(r.hardware) for r in used})
    commits = sorted(
        {r.git_commit[:12] + ("+dirty" if r.git_commit.endswith("+dirty") else "") for r in used}
    )
    bench = sorted({f"{m.get('device', '?')} ({m['file']})" for m in measurements_used})
    lines = [
        f"**Ours** — data: {data} · profile `{env.profile}` · {seeds_text} · "
        f"hardware: {'; '.join(hardware) or 'no runs yet'} · git: {', '.join(commits) or '—'}"
        + (f" · benchmarks: {'; '.join(bench)}" if bench else "")
        + ".",
        f"**Paper** — the seed's Table {t.number} ({t.label}), transcribed in "
        f"`baselines/table{t.number}.csv`.",
        "Each paper line is followed by ours: value (Δ = ours − paper, same unit); **bold** = best "
        "of ours per column (per row where the methods are the columns; none where all of ours "
        "tie), and the paper's own bold on its lines. Values in the paper's units (IR, RR as "
        "fractions unless the paper prints %).",
    ]
    inits = sorted({_init(r.data["init"]) for r in used if r.data.get("init")})
    if inits:
        same = " (the same for every learned method)" if len(inits) == 1 else ""
        lines.append(f"**Initialisation** — {'; '.join(inits)}{same}.")
    return lines


def _init(init: dict) -> str:
    lr = (
        f" at lr {init['lr']:g}" if init.get("lr") is not None else ""
    )  # records from before it was kept: none
    if init.get("from", "scratch") == "scratch":
        return f"from scratch{lr}"
    return (
        f"MATR weights from the trunk `{init['from']}` (sha256 {str(init.get('sha256'))[:12]}), "
        f"then fine-tuned{lr}"
    )


def paired_lines(
    plan: TablePlan, env: Environment, records: dict[str, RunRecord]
) -> list[PairedLine]:
    """Each method of the table's rows (but the control and the oracle) against the control, per
    setting, on the seeds both have records of (their saved correspondences beside them)."""
    from mincd_bench.bench.reporting.compare import versus_of_specs

    t = plan.table
    control = t.paired
    methods: list[tuple[str, str]] = []
    for block in t.blocks:
        for row in block.rows:
            m = row.fields.get("method")
            if (
                m
                and m not in (control, "oracle")
                and not row.fields.get("variant")
                and m not in [x for x, _ in methods]
            ):
                methods.append((m, row.label))
    out = []
    for setting in t.settings:

        def specs(method, setting=setting):
            found = {}
            for seed in env.seeds:
                run = plan.runs.get(RunKey(method, setting, "", seed))
                if run is not None and run.spec is not None and run.spec.run_id in records:
                    found[seed] = run.spec
            return found

        control_specs = specs(control)
        for method, label in methods:
            method_specs = specs(method)
            v, why = versus_of_specs(method, method_specs, control_specs, control)
            seeds = tuple(sorted(set(method_specs) & set(control_specs)))
            out.append(
                PairedLine(
                    setting,
                    label,
                    method,
                    v,
                    seeds if v is not None else (),
                    "" if v is not None else f"{setting}, {label}: {why}",
                )
            )
    return out


def render_table(
    plan: TablePlan,
    records: dict[str, RunRecord],
    failures: dict[str, str],
    env: Environment,
    baselines: Baselines | None = None,
    measurements: Measurements | None = None,
    paired: list[PairedLine] | None = None,
) -> RenderedTable:
    """Every cell of the table from the given records (by run id); nothing is read but the inputs
    and, for the paired section (``paired`` None: computed), the records' saved correspondences."""
    t = plan.table
    baselines = load_baselines(t.number) if baselines is None else baselines
    measurements = load_measurements() if measurements is None else measurements
    cells = []
    for block, i, row, j, col, cell in t.cells():
        rc = RenderedCell(block, i, row, j, col, cell)
        rc.paper = paper_value(baselines, block.id, row.label, col.label, cell.metric)
        if cell.source == "run" and cell.method is not None:
            _fill_run(rc, plan, env, records, failures)
        elif cell.source == "bench":
            _fill_bench(rc, env, measurements)
        cells.append(rc)
    for rc in cells:
        if rc.cell.source == "gain":
            _fill_gain(
                rc, [c for c in cells if c.block is rc.block and c.row_index == rc.row_index]
            )
    for rc in cells:
        if rc.ours is not None and rc.paper is not None and rc.paper.value is not None:
            rc.diff = rc.ours - rc.paper.value
    used_ids = {run.spec.run_id for run in plan.runs.values() if run.spec is not None}
    used = [records[i] for i in sorted(used_ids) if i in records]
    bench_used = [
        measurements[(c.cell.method, env.profile)]
        for c in cells
        if c.cell.source == "bench" and (c.cell.method, env.profile) in measurements
    ]
    rt = RenderedTable(t, cells, caption(plan, env, used, bench_used))
    if t.paired:
        rt.paired = paired_lines(plan, env, records) if paired is None else paired
    _mark_best(rt)
    for block in t.blocks:  # number the footnotes in layout order
        for _, row_cells, kind in rt.lines(block):
            for c in row_cells:
                rt.segments(c, kind)
    rt.paired_rows()
    return rt


def tables_dir() -> Path:
    return results_dir() / "tables"


def write_table(rt: RenderedTable, out_dir: Path | None = None) -> list[Path]:
    """``tableN.csv``, ``tableN.md`` and ``tableN.png`` (atomically) in ``out_dir``."""
    from mincd_bench.bench.reporting.plots import plot_table

    out_dir = Path(out_dir or tables_dir())
    stem = out_dir / f"table{rt.table.number}"
    paths = [stem.with_suffix(".csv"), stem.with_suffix(".md"), stem.with_suffix(".png")]
    atomic_write_text(paths[0], rt.to_csv())
    atomic_write_text(paths[1], rt.to_markdown())
    plot_table(rt, paths[2])
    return paths


def render_and_write(
    plan: TablePlan, records, failures, env: Environment, console=None, out_dir: Path | None = None
) -> list[Path]:
    """Renders, writes the files and prints the rich table; returns the written paths."""
    rt = render_table(plan, records, failures, env)
    paths = write_table(rt, out_dir)
    if console is not None:
        rt.print_rich(console)
        console.print(f"wrote {', '.join(str(p) for p in paths)}")
    return paths
