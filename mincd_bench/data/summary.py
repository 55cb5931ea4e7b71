"""The prepare summary, ``DST/summary.json``: what ``data prepare`` made of a raw dataset.

Written by :func:`mincd_bench.data.prepare.prepare_dataset` (and marked partial by
:func:`mincd_bench.data.render_plan.ensure_synthetic` when only some sequences of a stand-in are
prepared); read by the registry (complete? which dataset, synthetic?), the pair reader (the dataset
name) and the run records (source, parameters, pairs). The JSON layout is the one ``data prepare``
has always written (keys sorted; stats of nothing hold only their count):
:meth:`PrepareSummary.from_json` reads such a file and :meth:`PrepareSummary.write` writes it back
byte for byte. A prepared folder from elsewhere (the 2D3D-MATR release) has no summary:
:meth:`PrepareSummary.read` gives None.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from mincd_bench.atomic import atomic_write_bytes
from mincd_bench.errors import InputError

SUMMARY_FILE = "summary.json"
STATS = ("overlap_kept", "overlap_all", "points_kept")  # fields that are Stats
PARTIAL = ("sequences_prepared", "sequences")  # only in the summary of a stand-in prepared in part


@dataclass(frozen=True)
class Stats:
    """Count, min, median, mean and max of some values (only the count when there are none)."""

    count: int
    min: float | None = None
    median: float | None = None
    mean: float | None = None
    max: float | None = None

    def to_json(self) -> dict[str, float]:
        return {
            f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None
        }


@dataclass(frozen=True)
class PrepareProvenance:
    """Where the pairs came from: the raw folder, its format and dataset name(s) (comma-joined),
    whether it is a synthetic render, its manifest (``SRC/dataset.json``, empty without one) and
    the prepare parameters (as in ``DST/prepare.json``)."""

    source: str
    format: str
    dataset: str
    synthetic: bool
    source_info: dict[str, Any]
    parameters: dict[str, Any]


@dataclass(frozen=True)
class PrepareSummary:
    """``DST/summary.json``.

    Attributes:
        dataset, synthetic: as in the provenance (the names the registry reads).
        complete: every fragment asked for was prepared (False: an error, an interrupt, or a
            stand-in prepared in part).
        pairs, fragments: split -> pairs kept, fragments considered.
        scenes: scene -> split -> ``{"fragments": n, "pairs": n}``.
        overlap_kept, overlap_all, points_kept: overlap of the kept / of every fragment, points of
            the kept.
        written: UTC time, ISO 8601.
        sequences_prepared, sequences: a stand-in prepared in part: its sequences prepared so far,
            of all (None otherwise).
    """

    dataset: str
    synthetic: bool
    complete: bool
    pairs: dict[str, int]
    fragments: dict[str, int]
    scenes: dict[str, dict[str, dict[str, int]]]
    overlap_kept: Stats
    overlap_all: Stats
    points_kept: Stats
    provenance: PrepareProvenance
    written: str
    sequences_prepared: int | None = None
    sequences: int | None = None

    @classmethod
    def from_json(cls, body: dict[str, Any]) -> PrepareSummary:
        """The summary of a parsed ``summary.json`` (KeyError: a key is missing; TypeError: one is
        unknown)."""
        stats = {k: Stats(**body[k]) for k in STATS}
        partial = {k: body[k] for k in PARTIAL if k in body}
        plain = {
            f.name: body[f.name]
            for f in fields(cls)
            if f.name not in (*STATS, *PARTIAL, "provenance")
        }
        return cls(**plain, **stats, **partial, provenance=PrepareProvenance(**body["provenance"]))

    def to_json(self) -> dict[str, Any]:
        """The JSON body, as :func:`~mincd_bench.data.prepare.prepare_dataset` has always written
        it."""
        body = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name not in (*STATS, *PARTIAL, "provenance")
        }
        body.update({k: getattr(self, k).to_json() for k in STATS})
        body.update({k: getattr(self, k) for k in PARTIAL if getattr(self, k) is not None})
        body["provenance"] = asdict(self.provenance)
        return body

    def write(self, root: str | Path) -> None:
        """``root/summary.json`` (atomic; keys sorted)."""
        atomic_write_bytes(
            Path(root) / SUMMARY_FILE, json.dumps(self.to_json(), indent=2, sort_keys=True).encode()
        )

    @classmethod
    def read(cls, root: str | Path) -> PrepareSummary | None:
        """``root/summary.json``, or None when the folder has none; one that is not a summary is an
        InputError."""
        path = Path(root) / SUMMARY_FILE
        if not path.is_file():
            return None
        try:
            return cls.from_json(json.loads(path.read_text()))
        except ValueError as err:
            raise InputError(
                path, f"expected the JSON summary `data prepare` writes ({err})"
            ) from None
        except KeyError as err:
            raise InputError(
                path, f"expected the summary `data prepare` writes, missing key {err}"
            ) from None
        except TypeError as err:
            raise InputError(path, f"expected the summary `data prepare` writes ({err})") from None
