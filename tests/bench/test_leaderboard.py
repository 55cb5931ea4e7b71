"""The leaderboard: grouping, ranking by RR then IR, the oracle as upper bound, the paper's
reference rows."""

import csv
import io

import pytest

from mincd_bench.bench.reporting.leaderboard import (
    build_groups,
    dataset_kind,
    paper_groups,
    render_leaderboard,
    write_leaderboard,
)
from mincd_bench.bench.reporting.records import RunSpec, write_record
from tests.bench.fakes import fake_record

SEVEN = ("chess", "fire", "heads", "office", "pumpkin", "kitchen", "stairs")


@pytest.fixture(autouse=True)
def results_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path))
    return tmp_path


def record(
    method, train, ir, rr, seed=0, data="synthetic", overrides=(), test_data="", scenes=SEVEN
):
    spec = RunSpec(method, train, (), data, "cpu", seed, overrides, test_data)
    metrics = {s: {"IR": ir, "RR@0.05": rr, "RR@0.1": min(1.0, rr + 0.1)} for s in scenes}
    if train and not test_data:  # the trained-on scene scores high; it must not count in the score
        metrics[train[0]] = {"IR": 0.99, "RR@0.05": 0.99, "RR@0.1": 0.99}
    return fake_record(spec, metrics)


def test_ranking_oracle_and_seeds():
    recs = [
        record("matr", ("office",), 0.40, 0.50),
        record("matr", ("office",), 0.44, 0.54, seed=1),
        record("mincd", ("office",), 0.30, 0.60),
        record("bpnp", ("office",), 0.45, 0.60),
        record("oracle", (), 0.97, 1.0, overrides=("oracle.noise_px=1.0", "oracle.outliers=0.0")),
    ]
    groups = build_groups(recs)
    assert len(groups) == 1
    g = groups[0]
    assert [e.method for e in g.entries] == [
        "oracle",
        "bpnp",
        "mincd",
        "matr",
    ]  # RR tie -> IR decides
    assert [e.rank for e in g.entries] == ["bound", "1", "2", "3"]
    matr = g.entries[-1]
    assert matr.rr == pytest.approx(0.52) and matr.rr_std == pytest.approx(0.028284, abs=1e-6)
    assert matr.ir == pytest.approx(0.42) and matr.seeds == (0, 1)
    assert g.entries[0].rr == pytest.approx(1.0) and g.rr_metric == "RR@0.05"


def test_groups_split_by_setting_and_test_data_thresholds():
    recs = [
        record("matr", ("office",), 0.4, 0.5),
        record("matr", ("chess",), 0.4, 0.5),
        record(
            "matr", ("kitchen",), 0.3, 0.4, test_data="synthetic-rgbdv2-like", scenes=("S1", "S2")
        ),
    ]
    groups = build_groups(recs)
    assert len(groups) == 3
    rgbd = next(g for g in groups if "rgbdv2" in g.label)
    assert rgbd.rr_metric == "RR@0.1" and rgbd.entries[0].rr == pytest.approx(
        0.5
    )  # other data: every scene counts
    assert (
        dataset_kind("/data/ScanNet/prepared") == "scannet"
        and dataset_kind("synthetic") == "7scenes"
    )


def test_paper_reference_rows():
    refs = paper_groups()
    t1 = [g for g in refs if g.label.startswith("Table 1")]
    assert len(t1) == 3 and len(refs) == 3 + 3 + 1 + 1
    office = next(g for g in t1 if "office" in g.label)
    assert office.entries[0].label == "+MinCD-Net (paper)" and office.entries[
        0
    ].rr == pytest.approx(0.647)
    assert {e.label for e in office.entries} >= {"P2-Net (paper)", "MATR (paper)"}
    t3 = next(g for g in refs if g.label.startswith("Table 3"))
    lcd = next(e for e in t3.entries if e.label.startswith("LCD"))
    assert lcd.rr is None and "0.3 m" in lcd.label


def test_render_marks_the_paper_and_inlines_it_on_real_data(results_tmp):
    recs = [
        record("matr", ("office",), 0.4, 0.5),
        record("matr", ("office",), 0.4, 0.5, data="/data/7scenes"),
    ]
    md, table = render_leaderboard(recs)
    assert (
        "synthetic stand-in `synthetic`" in md
        and "## The paper's numbers (real datasets, as published)" in md
    )
    real = md.split("## train 7-Scenes `/data/7scenes`")[1].split("## ")[0]
    synthetic = md.split("## train 7-Scenes (synthetic stand-in `synthetic`)")[1].split("## ")[0]
    assert (
        "| ref | MATR (paper) | published | real (7-Scenes, the paper's) | 0.491 | 0.456 |" in real
    )
    assert "(paper)" not in synthetic
    rows = list(csv.DictReader(io.StringIO(table)))
    assert {r["kind"] for r in rows} == {"ours", "paper"}
    assert all(r["source"].startswith("baselines/") for r in rows if r["kind"] == "paper")


def test_every_row_says_profile_and_data_and_smoke_runs_are_never_ranked(tmp_path):
    folder = str(tmp_path / "my-synthetic")  # a synthetic dataset passed by path
    recs = [
        record("matr", ("office",), 0.4, 0.5, data="/data/7scenes"),
        fake_record(
            RunSpec("matr", ("office",), (), "/data/7scenes", "smoke"),
            {"fire": {"IR": 0.9, "RR@0.05": 0.9}},
        ),
        fake_record(
            RunSpec("mincd", ("office",), (), "/data/7scenes", "smoke"),
            {"fire": {"IR": 0.1, "RR@0.05": 0.1}},
        ),
        record("matr", ("office",), 0.3, 0.4, data=folder),
    ]
    recs[3].data = {"name": "my-synthetic", "synthetic": True}
    md, table = render_leaderboard(recs)
    smoke = md.split("· profile smoke (smoke: test sizes, not ranked)")[1].split("## ")[0]
    assert smoke.splitlines()[4:6] == [
        f"| — | MATR | smoke | real `/data/7scenes` | 0.900 | 0.900 | 1 | {recs[1].run_id} |",
        f"| — | +MinCD-Net | smoke | real `/data/7scenes` | 0.100 | 0.100 | 1 | {recs[2].run_id} |",
    ]
    assert "(paper)" not in smoke  # never beside the paper's numbers
    cpu = md.split(
        "## train 7-Scenes `/data/7scenes`: office → test same data: all · profile cpu\n"
    )[1].split("## ")[0]
    assert cpu.splitlines()[3].startswith(
        "| 1 | MATR | cpu | real `/data/7scenes` | 0.500 | 0.400 |"
    )
    mine = md.split(f"`{folder}`: office")[1].split("## ")[0]
    assert mine.splitlines()[4].startswith(
        f"| 1 | MATR | cpu | synthetic `{folder}` | 0.400 | 0.300 |"
    )
    assert "(paper)" not in mine  # a synthetic folder is not the paper's data
    rows = [r for r in csv.DictReader(io.StringIO(table)) if r["kind"] == "ours"]
    assert [(r["rank"], r["profile"], r["data"]) for r in rows] == [
        ("1", "cpu", "real `/data/7scenes`"),
        ("—", "smoke", "real `/data/7scenes`"),
        ("—", "smoke", "real `/data/7scenes`"),
        ("1", "cpu", f"synthetic `{folder}`"),
    ]


def test_write_from_stored_records_and_cli(results_tmp):
    from mincd_bench.cli import main

    write_record(record("matr", ("office",), 0.4, 0.5))
    paths = write_leaderboard()
    assert [p.name for p in paths] == ["LEADERBOARD.md", "LEADERBOARD.csv"]
    assert "| 1 | MATR |" in paths[0].read_text()
    assert main(["leaderboard"]) == 0
    assert (results_tmp / "LEADERBOARD.md").read_text() == paths[0].read_text()


def test_a_test_of_a_given_checkpoint_is_labelled_as_training_nothing():
    """As the console's run title says it: ``-`` where the run trains nothing, ``all`` for every
    train scene."""
    trunk_eval = RunSpec("matr", (), (), "synthetic", "cpu", checkpoint="results/trunk/matr-cpu.pt")
    every_scene = RunSpec("matr", (), (), "synthetic", "cpu")
    assert [s.train_label for s in (trunk_eval, every_scene, RunSpec("oracle", (), ()))] == [
        "-",
        "all",
        "-",
    ]
    md, _ = render_leaderboard([fake_record(trunk_eval, {s: {"IR": 0.2} for s in SEVEN})])
    assert "## train 7-Scenes (synthetic stand-in `synthetic`): - → test same data: all" in md
