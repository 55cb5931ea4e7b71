"""Paper-table specs (``experiments/tableN.yaml``) and where each dataset's data come from.

A spec says which runs a table needs and how to lay it out. Schema (keys not listed are errors)::

    table: 1                     # the paper's table number (the LaTeX label's number, see
                                 # baselines/README.md)
    label: tab:res_1             # its \\label in the seed
    title: ...                   # one line
    paper_caption: ...           # the paper's caption, plain text
    format: fraction3            # default value format (FORMATS)
    settings:                    # what a run trains and tests on, by name
      chess:
        train: {dataset: 7scenes, scenes: [chess]}     # scenes: a list, or `all` (every scene
                                                       # of the split)
        test:  {dataset: 7scenes, scenes: all}
    variants:                    # optional: config overrides by name (ablations, the oracle's
                                 # noise)
      fast: {overrides: [mincd.detector=fast], needs: []}   # needs: config keys that must be
                                                            # non-null
    rows: [...]                  # optional default rows of every block
    paired: {control: matr}      # optional: each other method of the rows vs this control on the
                                 # same test pairs (paired differences with intervals,
                                 # mincd_bench/bench/reporting/compare.py)
    blocks:                      # the paper's sub-tables, in order
      - id: chess-IR             # = `block` in baselines/tableN.csv
        corner: IR               # top-left header cell
        cell: {setting: chess, metric: IR}          # defaults for every cell of the block
        rows: [{label: MATR, method: matr}, ...]     # label = `row` in the baselines
        columns: [{label: Chess→Chess, scene: chess}, {label: AVG†, scenes: [fire, heads]}]

A cell's fields are merged from ``block.cell``, then its row, then its column (later wins):
``method`` (a suite method key; absent = a paper-only entry), ``variant``, ``setting``, ``metric``
(a record metric: IR, FMR, PIR, RR@0.05, RR@0.1, RRE, RTE, key_precision, ...), ``scene`` (one
test scene) or ``scenes`` (a list averaged per scene first, or ``all``), ``source`` (``run``,
default; ``bench``: a field of ``results/bench/*.json``, named by ``bench``; ``gain``: column
``of[0]`` minus column ``of[1]`` of the same row), ``format`` and ``reference`` (true: an upper
bound such as the oracle, never marked best).

Datasets are named by key (``7scenes``, ``rgbdv2``, ``scannet``, ``realsense``);
:class:`DataSources` maps each to the synthetic stand-in or a real path given on the command line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mincd_bench.config import ROOT
from mincd_bench.errors import InputError
from mincd_bench.methods import PAPER_NAMES

SPEC_DIR = ROOT / "experiments"
BASELINE_DIR = ROOT / "baselines"
TABLES = tuple(range(1, 9))
SEVEN_SCENES = ("chess", "fire", "heads", "office", "pumpkin", "kitchen", "stairs")


@dataclass(frozen=True)
class Dataset:
    """One of the paper's datasets: its display name, synthetic stand-in, CLI flag and RR metric."""

    key: str
    name: str
    standin: str
    flag: str
    rr: str = "RR@0.05"


# The stand-in of 7-Scenes is `synthetic` (the registry's alias of synthetic-7scenes), so that a
# table's runs are the same runs (same id) as `mincd-bench run --data synthetic`.
DATASETS = {
    "7scenes": Dataset("7scenes", "7-Scenes", "synthetic", "--data"),
    "rgbdv2": Dataset(
        "rgbdv2", "RGB-D Scenes V2", "synthetic-rgbdv2-like", "--data-rgbdv2", "RR@0.1"
    ),
    "scannet": Dataset("scannet", "ScanNet", "synthetic-scannet-like", "--data-scannet"),
    "realsense": Dataset(
        "realsense", "self-collected (RealSense)", "synthetic-realsense-like", "--data-realsense"
    ),
}
STANDINS = {d.standin: d.key for d in DATASETS.values()} | {"synthetic-7scenes": "7scenes"}


@dataclass(frozen=True)
class ValueFormat:
    """How a cell prints a value: ``scale`` from the record's unit to the printed one, ``decimals``,
    and the ``suffix`` after the number (a gain also prints an arrow before it)."""

    scale: float
    decimals: int
    suffix: str = ""


FORMATS = {
    "fraction3": ValueFormat(1.0, 3),  # 0.516, as the paper prints IR and RR
    "percent1": ValueFormat(100.0, 1, "%"),  # 51.0% (Table 8's RR)
    "int": ValueFormat(1.0, 0),  # 127 (ms, MB)
    "million1": ValueFormat(1e-6, 1),  # 28.2 (parameters, from a count)
    "thousand1": ValueFormat(1e-3, 1, "K"),  # 8.4K (keypoints, from a count)
    "gain_pp1": ValueFormat(
        100.0, 1, "%"
    ),  # ↑ 9.4% (percentage points, from a difference of fractions)
}
LOWER_IS_BETTER = ("RRE", "RTE", "train_step_ms", "params_m", "gpu_memory_mb")
NO_BEST = ("key_count", "pairs")
SCENE_ALIASES = {"kitchen": ("redkitchen",)}  # the 7-Scenes release calls its kitchen `redkitchen`
SCENE_PREFIXES = ("7-scenes-", "7scenes-")
CELL_KEYS = {
    "method",
    "variant",
    "setting",
    "metric",
    "scene",
    "scenes",
    "source",
    "bench",
    "of",
    "format",
    "reference",
}


def scene_matches(wanted: str, present: str) -> bool:
    """True if a data set's scene name ``present`` is the table's scene ``wanted`` (aliases,
    prefixes)."""
    p = present.lower()
    for prefix in SCENE_PREFIXES:
        if p.startswith(prefix):
            p = p[len(prefix) :]
    w = wanted.lower()
    return p == w or p in SCENE_ALIASES.get(w, ())


def higher_is_better(metric: str) -> bool | None:
    """Direction of a metric for marking the best; ``None`` = no best (counts)."""
    if metric in NO_BEST:
        return None
    return metric not in LOWER_IS_BETTER


def format_value(value: float | None, fmt: str, signed: bool = False) -> str:
    """A value already in printed units -> text with the format's decimals (no suffix)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    decimals = FORMATS[fmt].decimals
    return f"{value:+.{decimals}f}" if signed else f"{value:.{decimals}f}"


@dataclass(frozen=True)
class DataSources:
    """Where each dataset comes from: ``data`` (``--data``) and per-dataset paths
    (``--data-<key>``).

    ``data == "synthetic"``: every dataset without its own path is its synthetic stand-in.
    ``data == PATH``: 7-Scenes is PATH; other datasets only exist when their own path is given.
    """

    data: str = "synthetic"
    paths: tuple[tuple[str, str], ...] = ()

    def __post_init__(self):
        unknown = [k for k, _ in self.paths if k not in DATASETS]
        if unknown:
            raise InputError(f"dataset {unknown[0]}", f"expected one of {', '.join(DATASETS)}")
        object.__setattr__(self, "paths", tuple(sorted(self.paths)))

    def source(self, dataset: str) -> str | None:
        """The RunSpec ``data`` string of a dataset, or ``None`` when it is not at hand."""
        own = dict(self.paths).get(dataset)
        if own:
            return own
        if self.data == "synthetic":
            return DATASETS[dataset].standin
        return self.data if dataset == "7scenes" else None

    def missing(self, dataset: str) -> str:
        d = DATASETS[dataset]
        return f"needs the {d.name} path ({d.flag} PATH)"

    def describe(self, dataset: str) -> str:
        d, src = DATASETS[dataset], self.source(dataset)
        if src is None:
            return f"{d.name}: not at hand ({d.flag} PATH)"
        if src in STANDINS:
            return (
                f"{d.name}: synthetic stand-in `{src}` (rendered by this suite, not the paper's "
                f"data)"
            )
        return f"{d.name}: `{src}`"


@dataclass(frozen=True)
class Side:
    """One side of a setting: a dataset key and its scenes (``()`` = every scene of the split)."""

    dataset: str
    scenes: tuple[str, ...]

    def describe(self) -> str:
        name = DATASETS[self.dataset].name
        return (
            f"{name} {'+'.join(self.scenes)}"
            if self.scenes
            else f"{name} (all scenes of the split)"
        )


@dataclass(frozen=True)
class Setting:
    name: str
    train: Side
    test: Side


@dataclass(frozen=True)
class Variant:
    name: str
    overrides: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()


@dataclass(frozen=True)
class Item:
    """A row or a column: its label and the cell fields it sets."""

    label: str
    fields: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)


@dataclass(frozen=True)
class Cell:
    """The merged fields of one table cell (see the module docstring)."""

    method: str | None = None
    variant: str | None = None
    setting: str | None = None
    metric: str | None = None
    scenes: tuple[str, ...] | None = None  # None: every test scene of the record
    source: str = "run"
    bench: str | None = None
    of: tuple[str, str] | None = None
    format: str = "fraction3"
    reference: bool = False

    @property
    def ours(self) -> bool:
        """Whether this suite can fill the cell (a method, a bench field or a gain)."""
        return self.source in ("bench", "gain") or self.method is not None


@dataclass(frozen=True)
class Block:
    id: str
    corner: str
    cell: dict[str, Any] = field(hash=False, compare=False)
    rows: tuple[Item, ...]
    columns: tuple[Item, ...]

    def merged(self, row: Item, column: Item, default_format: str) -> Cell:
        body = {"format": default_format, **self.cell, **row.fields, **column.fields}
        scenes = body.pop("scenes", None)
        scene = body.pop("scene", None)
        if scene is not None:
            scenes = (scene,)
        elif scenes == "all" or scenes is None:
            scenes = None
        else:
            scenes = tuple(scenes)
        of = body.pop("of", None)
        return Cell(scenes=scenes, of=tuple(of) if of else None, **body)

    @property
    def method_axis(self) -> str:
        """``rows`` if the rows name the methods/variants (Table 1), else ``columns`` (Table 4)."""
        return (
            "rows" if any({"method", "variant"} & set(r.fields) for r in self.rows) else "columns"
        )


@dataclass(frozen=True)
class TableSpec:
    number: int
    label: str
    title: str
    paper_caption: str
    format: str
    settings: dict[str, Setting] = field(hash=False, compare=False)
    variants: dict[str, Variant] = field(hash=False, compare=False)
    blocks: tuple[Block, ...] = ()
    path: Path | None = None
    paired: str | None = (
        None  # the control method of the paired differences (``paired: {control: ...}``)
    )

    def cells(self):
        """``(block, row_index, row, column_index, column, cell)`` in layout order."""
        for block in self.blocks:
            for i, row in enumerate(block.rows):
                for j, col in enumerate(block.columns):
                    yield block, i, row, j, col, block.merged(row, col, self.format)

    def datasets(self) -> list[str]:
        """Dataset keys the table's runs use, in a stable order."""
        used = {s.train.dataset for s in self.settings.values()} | {
            s.test.dataset for s in self.settings.values()
        }
        return [k for k in DATASETS if k in used]


def _first(names) -> str:
    return sorted(names)[0] if names else ""


def _expect(cond: bool, path: Path, what: str) -> None:
    if not cond:
        raise InputError(path, what)


def _side(body: Any, path: Path, where: str) -> Side:
    _expect(
        isinstance(body, dict) and set(body) <= {"dataset", "scenes"} and "dataset" in body,
        path,
        f"{where}: expected {{dataset: KEY, scenes: [..] | all}}",
    )
    _expect(
        body["dataset"] in DATASETS,
        path,
        f"{where}: dataset {body['dataset']!r} is not one of {', '.join(DATASETS)}",
    )
    scenes = body.get("scenes", "all")
    _expect(
        scenes == "all" or (isinstance(scenes, list) and all(isinstance(s, str) for s in scenes)),
        path,
        f"{where}: scenes must be a list of names or `all`",
    )
    return Side(body["dataset"], () if scenes == "all" else tuple(scenes))


def _items(body: Any, path: Path, where: str) -> tuple[Item, ...]:
    _expect(
        isinstance(body, list) and body,
        path,
        f"{where}: expected a non-empty list of {{label: ..., ...}}",
    )
    out = []
    for k, item in enumerate(body):
        _expect(
            isinstance(item, dict) and isinstance(item.get("label"), str),
            path,
            f"{where}[{k}]: expected a mapping with a string `label`",
        )
        fields = {key: v for key, v in item.items() if key != "label"}
        bad = set(fields) - CELL_KEYS
        _expect(
            not bad,
            path,
            f"{where}[{k}] ({item['label']}): unknown key {_first(bad)!r}; "
            f"cell keys are {', '.join(sorted(CELL_KEYS))}",
        )
        out.append(Item(item["label"], fields))
    return tuple(out)


def load_table(number: int | str, spec_dir: Path | None = None) -> TableSpec:
    """Reads and checks ``experiments/table<number>.yaml``; errors name the file and the key."""
    path = Path(spec_dir or SPEC_DIR) / f"table{number}.yaml"
    if not path.is_file():
        raise InputError(
            path, f"expected the spec of table {number} (tables are {TABLES[0]}..{TABLES[-1]})"
        )
    try:
        body = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise InputError(path, f"not valid YAML ({err.__class__.__name__})") from err
    known = {
        "table",
        "label",
        "title",
        "paper_caption",
        "format",
        "settings",
        "variants",
        "rows",
        "blocks",
        "paired",
    }
    _expect(isinstance(body, dict), path, "expected a mapping at the top level")
    _expect(not set(body) - known, path, f"unknown top-level key {_first(set(body) - known)!r}")
    _expect(body.get("table") == int(number), path, f"expected `table: {number}`")
    fmt = body.get("format", "fraction3")
    settings = {}
    for name, s in (body.get("settings") or {}).items():
        _expect(
            isinstance(s, dict) and set(s) == {"train", "test"},
            path,
            f"settings.{name}: expected train and test",
        )
        settings[name] = Setting(
            name,
            _side(s["train"], path, f"settings.{name}.train"),
            _side(s["test"], path, f"settings.{name}.test"),
        )
    variants = {}
    for name, v in (body.get("variants") or {}).items():
        _expect(
            isinstance(v, dict) and set(v) <= {"overrides", "needs"},
            path,
            f"variants.{name}: expected {{overrides: [KEY=VALUE], needs: [KEY]}}",
        )
        variants[name] = Variant(name, tuple(v.get("overrides") or ()), tuple(v.get("needs") or ()))
    default_rows = body.get("rows")
    blocks = []
    for k, b in enumerate(body.get("blocks") or []):
        where = f"blocks[{k}]"
        _expect(
            isinstance(b, dict) and isinstance(b.get("id"), str),
            path,
            f"{where}: expected a mapping with an `id`",
        )
        bad = set(b) - {"id", "corner", "cell", "rows", "columns"}
        _expect(not bad, path, f"{where}: unknown key {_first(bad)!r}")
        cell = b.get("cell") or {}
        _expect(
            isinstance(cell, dict) and not set(cell) - CELL_KEYS,
            path,
            f"{where}.cell: unknown cell key",
        )
        blocks.append(
            Block(
                b["id"],
                str(b.get("corner", "")),
                cell,
                _items(b.get("rows", default_rows), path, f"{where}.rows"),
                _items(b.get("columns"), path, f"{where}.columns"),
            )
        )
    _expect(bool(blocks), path, "expected at least one block")
    paired = body.get("paired")
    _expect(
        paired is None
        or (
            isinstance(paired, dict)
            and set(paired) == {"control"}
            and paired["control"] in PAPER_NAMES
        ),
        path,
        f"paired: expected {{control: METHOD}}, METHOD one of {', '.join(PAPER_NAMES)}",
    )
    spec = TableSpec(
        int(number),
        str(body.get("label", "")),
        str(body.get("title", "")),
        " ".join(str(body.get("paper_caption", "")).split()),
        fmt,
        settings,
        variants,
        tuple(blocks),
        path,
        paired=paired["control"] if paired else None,
    )
    _check_cells(spec, path)
    return spec


def _check_cells(spec: TableSpec, path: Path) -> None:
    for block, _, row, _, col, cell in spec.cells():
        where = f"block {block.id}, row {row.label!r}, column {col.label!r}"
        _expect(
            cell.format in FORMATS,
            path,
            f"{where}: format {cell.format!r} is not one of {', '.join(FORMATS)}",
        )
        _expect(
            cell.source in ("run", "bench", "gain"),
            path,
            f"{where}: source must be run, bench or gain",
        )
        _expect(
            cell.method is None or cell.method in PAPER_NAMES,
            path,
            f"{where}: method {cell.method!r} is not one of {', '.join(PAPER_NAMES)}",
        )
        if cell.source == "gain":
            labels = [c.label for c in block.columns]
            _expect(
                bool(cell.of) and all(o in labels for o in cell.of),
                path,
                f"{where}: a gain needs `of: [COLUMN, COLUMN]` naming columns of the block",
            )
        if cell.source == "bench":
            _expect(
                bool(cell.bench) and cell.method is not None,
                path,
                f"{where}: a bench cell needs `bench` and a method",
            )
        if cell.source == "run" and cell.method is not None:
            _expect(
                cell.setting in spec.settings,
                path,
                f"{where}: setting {cell.setting!r} is not in settings",
            )
            _expect(
                cell.variant is None or cell.variant in spec.variants,
                path,
                f"{where}: variant {cell.variant!r} is not in variants",
            )
            _expect(bool(cell.metric), path, f"{where}: no metric")


def load_tables(which: str | int) -> list[TableSpec]:
    """``all`` or one number -> the specs."""
    text = str(which).strip().lower()
    if text == "all":
        return [load_table(n) for n in TABLES]
    if not text.isdigit() or int(text) not in TABLES:
        raise InputError(
            f"table {which}", f"expected a table number {TABLES[0]}..{TABLES[-1]} or `all`"
        )
    return [load_table(int(text))]
