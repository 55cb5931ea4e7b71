"""Table specs: every spec loads, lines up with the paper's numbers, and bad specs name file and
key."""

import pytest

from mincd_bench.bench.reporting.baselines import read_baselines
from mincd_bench.bench.reporting.specs import (
    FORMATS,
    TABLES,
    DataSources,
    ValueFormat,
    format_value,
    load_table,
    load_tables,
    scene_matches,
)
from mincd_bench.errors import InputError

SUITE_ONLY = {"Oracle (GT + 1 px noise)"}  # our upper-bound row/column: not in the paper


@pytest.mark.parametrize("number", TABLES)
def test_spec_cells_and_baselines_line_up(number):
    spec = load_table(number)
    cells = {(b.id, r.label, c.label) for b, _, r, _, c, _ in spec.cells()}
    paper = {(v.block, v.row, v.column) for v in read_baselines(number)}
    assert paper <= cells, sorted(paper - cells)[:3]
    ours_only = {k for k in cells - paper if not ({k[1], k[2]} & SUITE_ONLY)}
    assert not ours_only, sorted(ours_only)[:3]


def test_thresholds_follow_the_paper():
    def metrics(n):
        return {(b.id, c.metric) for b, _, _, _, _, c in load_table(n).cells() if c.metric}

    assert ("rgbd-RR", "RR@0.1") in metrics(2) and ("scan-RR", "RR@0.05") in metrics(2)
    assert {m for _, m in metrics(4)} == {"IR", "RR@0.1"}
    assert {m for _, m in metrics(1)} == {"IR", "RR@0.05"}
    assert ("scannet", "RR@0.05") in metrics(3)


def test_table1_columns_and_unseen_average():
    spec = load_table(1)
    kitchen = next(b for b in spec.blocks if b.id == "kitchen-RR")
    assert [c.label for c in kitchen.columns][:3] == [
        "Kitchen→Kitchen",
        "Kitchen→Chess",
        "Kitchen→Fire",
    ]
    avg = kitchen.merged(kitchen.rows[1], kitchen.columns[-1], spec.format)
    assert avg.method == "matr" and avg.setting == "kitchen" and avg.metric == "RR@0.05"
    assert set(avg.scenes) == {"chess", "fire", "heads", "office", "pumpkin", "stairs"}
    assert kitchen.method_axis == "rows" and load_table(4).blocks[0].method_axis == "columns"


def test_load_tables_all_and_bad_number():
    assert [t.number for t in load_tables("all")] == list(TABLES)
    with pytest.raises(InputError, match="expected a table number"):
        load_tables("9")


def test_bad_spec_names_file_and_key(tmp_path):
    good = (load_table(6).path).read_text()
    (tmp_path / "table6.yaml").write_text(good.replace("variant: lcorr_key", "variant: nope"))
    with pytest.raises(InputError, match=r"table6.yaml.*variant 'nope' is not in variants"):
        load_table(6, tmp_path)
    (tmp_path / "table6.yaml").write_text(
        good.replace("{label: IR, metric: IR}", "{label: IR, metrik: IR}")
    )
    with pytest.raises(InputError, match="unknown key 'metrik'"):
        load_table(6, tmp_path)
    (tmp_path / "table6.yaml").write_text(
        good.replace("dataset: 7scenes, scenes: [office]", "dataset: kitti")
    )
    with pytest.raises(InputError, match="dataset 'kitti' is not one of"):
        load_table(6, tmp_path)
    (tmp_path / "table6.yaml").write_text("table: 6\nblocks: [\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_table(6, tmp_path)


def test_data_sources():
    syn = DataSources()
    assert (
        syn.source("7scenes") == "synthetic" and syn.source("scannet") == "synthetic-scannet-like"
    )
    assert syn.source("rgbdv2") == "synthetic-rgbdv2-like" and "stand-in" in syn.describe(
        "realsense"
    )
    real = DataSources("/data/7scenes", (("7scenes", "/data/7scenes"),))
    assert real.source("7scenes") == "/data/7scenes" and real.source("scannet") is None
    assert real.missing("scannet") == "needs the ScanNet path (--data-scannet PATH)"
    mixed = DataSources("synthetic", (("scannet", "/data/scannet"),))
    assert (
        mixed.source("scannet") == "/data/scannet"
        and mixed.source("rgbdv2") == "synthetic-rgbdv2-like"
    )
    with pytest.raises(InputError):
        DataSources("synthetic", (("kitti", "/x"),))


def test_scene_names_match_the_releases():
    assert scene_matches("kitchen", "redkitchen") and scene_matches("chess", "7-scenes-chess")
    assert not scene_matches("chess", "office") and scene_matches("S1", "S1")


def test_value_formats_print_with_their_decimals_and_suffix():
    """A format's fields by name: the scale applied by the table, the decimals of format_value, the
    suffix."""
    assert FORMATS["percent1"] == ValueFormat(scale=100.0, decimals=1, suffix="%")
    assert FORMATS["thousand1"] == ValueFormat(scale=1e-3, decimals=1, suffix="K")
    assert FORMATS["fraction3"] == ValueFormat(scale=1.0, decimals=3, suffix="")
    assert format_value(0.5164, "fraction3") == "0.516"
    assert format_value(51.04, "percent1") == "51.0"
    assert format_value(9.44, "gain_pp1", signed=True) == "+9.4"
    assert format_value(127.4, "int") == "127"
    assert format_value(float("nan"), "million1") == "—"
