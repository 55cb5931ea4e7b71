"""The prepare summary: the files the code before the typed summary wrote load, and write back byte
for byte."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from mincd_bench.bench.reporting.records import data_provenance
from mincd_bench.data.prepared import _default_dataset
from mincd_bench.data.registry import resolve_data
from mincd_bench.data.summary import PrepareSummary, Stats
from mincd_bench.errors import InputError

# Written before the typed summary: by `prepare_dataset` (the conftest's box room) and by
# `ensure_synthetic` for a stand-in prepared in part (a 15-frame 7-Scenes default, office train +
# chess test).
FIXTURES = Path(__file__).parent / "fixtures"
WHOLE, PARTIAL = FIXTURES / "prepare-summary.json", FIXTURES / "prepare-summary-partial.json"


@pytest.mark.parametrize("path", [WHOLE, PARTIAL], ids=["whole", "partial"])
def test_summaries_written_before_load_and_write_back_unchanged(path, tmp_path):
    summary = PrepareSummary.from_json(json.loads(path.read_text()))
    summary.write(tmp_path)
    assert (tmp_path / "summary.json").read_bytes() == path.read_bytes()
    assert PrepareSummary.read(tmp_path) == summary


def test_fields_of_a_whole_and_a_partial_summary():
    whole = PrepareSummary.from_json(json.loads(WHOLE.read_text()))
    assert (whole.dataset, whole.synthetic, whole.complete) == ("boxroom-test", True, True)
    assert whole.pairs == {"train": 6, "val": 2, "test": 8} and whole.fragments == whole.pairs
    assert whole.scenes["office"]["val"] == {"fragments": 1, "pairs": 1}
    assert whole.overlap_kept == Stats(
        16, 0.8726708074534162, 0.8845685628550323, 0.8972122830724284, 0.9344231491920331
    )
    assert whole.points_kept.max == 12308.0
    assert whole.provenance.source == "/tmp/e_raw/boxroom" and whole.provenance.format == "7scenes"
    assert (
        whole.provenance.parameters["fragment_frames"] == 6
        and whole.provenance.source_info["synthetic"] is True
    )
    assert (whole.sequences_prepared, whole.sequences) == (None, None)
    partial = PrepareSummary.from_json(json.loads(PARTIAL.read_text()))
    assert (partial.dataset, partial.complete, partial.sequences_prepared, partial.sequences) == (
        "synthetic-7scenes",
        False,
        3,
        21,
    )
    assert partial.pairs == {"train": 2, "val": 0, "test": 1}


def test_nothing_kept_writes_the_count_alone(tmp_path):
    whole = PrepareSummary.from_json(json.loads(WHOLE.read_text()))
    empty = dataclasses.replace(whole, overlap_kept=Stats(0), points_kept=Stats(0))
    assert empty.to_json()["overlap_kept"] == {"count": 0} and empty.to_json()["points_kept"] == {
        "count": 0
    }
    empty.write(tmp_path)
    assert PrepareSummary.read(tmp_path) == empty


def test_no_summary_is_none_and_a_bad_one_names_the_file_and_key(tmp_path):
    assert PrepareSummary.read(tmp_path) is None
    (tmp_path / "summary.json").write_text("{")
    with pytest.raises(InputError, match="summary.json.*JSON summary"):
        PrepareSummary.read(tmp_path)
    body = json.loads(WHOLE.read_text())
    del body["pairs"]
    (tmp_path / "summary.json").write_text(json.dumps(body))
    with pytest.raises(InputError, match="missing key 'pairs'"):
        PrepareSummary.read(tmp_path)


def test_readers_take_the_dataset_name_and_provenance_from_it(tiny_prepared):
    """The registry and the pair reader read the summary `data prepare` wrote (the box room's)."""
    resolved = resolve_data(tiny_prepared)
    assert (resolved.name, resolved.synthetic) == ("boxroom-test", True)
    assert resolved.summary == PrepareSummary.read(tiny_prepared) and resolved.summary.complete
    assert (
        _default_dataset(tiny_prepared) == "boxroom-test"
    )  # for pairs whose metadata has no dataset
    data = data_provenance(
        resolved
    )  # a record's data: its source and parameters from the provenance
    assert data["source"] == resolved.summary.provenance.source and data["source"].endswith(
        "boxroom"
    )
    assert data["parameters"]["fragment_frames"] == 6 and data["pairs"] == resolved.summary.pairs
