"""The paper's published numbers (``baselines/tableN.csv``), looked up by block, row and column.

One CSV per table, one line per printed number (see ``baselines/README.md``): ``table, label, block,
row, column, metric, threshold_m, train, test, value, unit, printed, bold, note, seed_line``.
``value`` is in the paper's printed unit (``unit``) and empty where the paper prints N/A;
``printed`` is the cell's plain text; ``seed_line`` the line of the seed's LaTeX it comes from.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from mincd_bench.bench.reporting.specs import BASELINE_DIR
from mincd_bench.errors import InputError

FIELDS = (
    "table",
    "label",
    "block",
    "row",
    "column",
    "metric",
    "threshold_m",
    "train",
    "test",
    "value",
    "unit",
    "printed",
    "bold",
    "note",
    "seed_line",
)


@dataclass(frozen=True)
class PaperValue:
    table: int
    label: str
    block: str
    row: str
    column: str
    metric: str
    threshold_m: float | None
    train: str
    test: str
    value: float | None
    unit: str
    printed: str
    bold: bool
    note: str
    seed_line: int


Baselines = dict[tuple[str, str, str], list[PaperValue]]


def read_baselines(number: int, directory: Path | None = None) -> list[PaperValue]:
    """Every line of ``baselines/table<number>.csv``; InputError names the file and the line."""
    path = Path(directory or BASELINE_DIR) / f"table{number}.csv"
    if not path.is_file():
        raise InputError(path, f"expected the paper's numbers of table {number}")
    out = []
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != FIELDS:
            raise InputError(path, f"expected the header {','.join(FIELDS)}")
        for line, r in enumerate(reader, start=2):
            try:
                out.append(
                    PaperValue(
                        int(r["table"]),
                        r["label"],
                        r["block"],
                        r["row"],
                        r["column"],
                        r["metric"],
                        float(r["threshold_m"]) if r["threshold_m"] else None,
                        r["train"],
                        r["test"],
                        float(r["value"]) if r["value"] else None,
                        r["unit"],
                        r["printed"],
                        r["bold"] == "1",
                        r["note"],
                        int(r["seed_line"]),
                    )
                )
            except ValueError as err:
                raise InputError(
                    f"{path}:{line}",
                    f"expected numbers in table/threshold_m/value/seed_line ({err})",
                ) from err
    return out


def load_baselines(number: int, directory: Path | None = None) -> Baselines:
    """``(block, row, column) -> [PaperValue]`` (several when one printed cell holds two
    numbers)."""
    out: Baselines = {}
    for v in read_baselines(number, directory):
        out.setdefault((v.block, v.row, v.column), []).append(v)
    return out


def paper_value(
    baselines: Baselines, block: str, row: str, column: str, metric: str | None
) -> PaperValue | None:
    """The paper's number at a cell: the one of ``metric`` if several, else the cell's main
    number."""
    found = baselines.get((block, row, column), [])
    for v in found:
        if v.metric == metric:
            return v
    main = [v for v in found if not v.metric.endswith("_increase")]
    return main[0] if main else None
