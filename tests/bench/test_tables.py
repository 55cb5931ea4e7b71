"""Rendering: fixed records -> the expected CSV and Markdown, byte for byte (tests/bench/golden/),
plus the semantics the golden files encode (mean ± std, Δ, best, reasons, units) checked directly.

Regenerate the golden files after an intended change with MINCD_UPDATE_GOLDEN=1 and read the diff.
"""

import math
import os
from pathlib import Path

import pytest

from mincd_bench.bench.reporting.plan import Environment, RunKey, plan_table
from mincd_bench.bench.reporting.specs import load_table
from mincd_bench.bench.reporting.tables import render_table, write_table
from tests.bench.fakes import fake_record

GOLDEN = Path(__file__).parent / "golden"
SEVEN = ("chess", "fire", "heads", "office", "pumpkin", "kitchen", "stairs")
S17 = tuple(f"S{k}" for k in range(1, 8))
BENCH = {
    ("matr", "smoke"): {
        "train_step_ms": 812.4,
        "params": 1234567,
        "peak_memory_mb": 950.2,
        "device": "CPU x2",
        "file": "matr.json",
    }
}


@pytest.fixture(autouse=True)
def results_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))
    return tmp_path


def metrics(scenes, ir0, rr0, step=0.01, extra=None):
    """Hand-made per-scene metrics: IR = ir0 + k*step, RR@0.05 = rr0 + k*step, RR@0.1 = min(1,
    RR@0.05 + 0.1)."""
    out = {}
    for k, s in enumerate(scenes):
        rr = round(rr0 + k * step, 6)
        out[s] = {
            "IR": round(ir0 + k * step, 6),
            "RR@0.05": rr,
            "RR@0.1": min(1.0, round(rr + 0.1, 6)),
            "FMR": 0.9,
            "PIR": 0.5,
            "RRE": 2.0,
            "RTE": 0.05,
            "pairs": 10.0,
            **(extra or {}),
        }
    return out


def permissive(profile, overrides, needs):
    return None


def setup_table(number, seeds, check=None):
    env = Environment(profile="smoke", seeds=seeds, check_config=check or permissive)
    return plan_table(load_table(number), env), env


def rec(plan, method, setting, variant, seed, m):
    spec = plan.runs[RunKey(method, setting, variant, seed)].spec
    return spec.run_id, fake_record(spec, m)


def table1():
    plan, env = setup_table(1, (0, 1))
    records = dict(
        [
            rec(plan, "matr", "chess", "", 0, metrics(SEVEN, 0.40, 0.50)),
            rec(plan, "matr", "chess", "", 1, metrics(SEVEN, 0.42, 0.54)),
            rec(
                plan, "matr", "office", "", 0, metrics(SEVEN[:-1], 0.45, 0.60)
            ),  # no `stairs`: n/a there
            rec(plan, "oracle", "chess", "gt_1px", 0, metrics(SEVEN, 0.95, 0.99, step=0.001)),
            rec(plan, "oracle", "chess", "gt_1px", 1, metrics(SEVEN, 0.96, 0.98, step=0.001)),
        ]
    )
    failures = {plan.runs[RunKey("matr", "kitchen", "", 1)].spec.run_id: "RuntimeError: boom"}
    return render_table(plan, records, failures, env, measurements={})


def table4():
    plan, env = setup_table(4, (0,))
    records = dict(
        [
            rec(plan, "matr", "std", "", 0, metrics(S17, 0.30, 0.40)),
            rec(plan, "oracle", "std", "gt_1px", 0, metrics(S17, 0.90, 0.95, step=0.0)),
        ]
    )
    return render_table(plan, records, {}, env, measurements={})


def table6():
    plan, env = setup_table(6, (0,))
    others = ("chess", "fire", "heads", "pumpkin", "kitchen", "stairs")
    records = dict(
        [
            rec(plan, "mincd", "office", "lcorr", 0, metrics(SEVEN, 0.45, 0.50)),
            rec(plan, "mincd", "office", "lcorr_key", 0, metrics(SEVEN, 0.47, 0.52)),
            rec(plan, "mincd", "office", "", 0, metrics(SEVEN, 0.55, 0.64)),
        ]
    )
    assert all(s in SEVEN for s in others)
    return render_table(plan, records, {}, env, measurements={})


def table8():
    plan, env = setup_table(8, (0,))
    records = dict(
        [
            rec(plan, "matr", "office", "", 0, metrics(SEVEN, 0.45, 0.50)),
            rec(plan, "mincd", "office", "", 0, metrics(SEVEN, 0.55, 0.66)),
        ]
    )
    return render_table(plan, records, {}, env, measurements=BENCH)


RENDERERS = {1: table1, 4: table4, 6: table6, 8: table8}


@pytest.mark.parametrize("number", sorted(RENDERERS))
def test_golden_csv_and_markdown(number):
    rt = RENDERERS[number]()
    for suffix, text in ((".csv", rt.to_csv()), (".md", rt.to_markdown())):
        path = GOLDEN / f"table{number}{suffix}"
        if os.environ.get("MINCD_UPDATE_GOLDEN"):
            path.write_text(text, encoding="utf-8")
        assert path.is_file(), f"missing golden file {path} (MINCD_UPDATE_GOLDEN=1 writes it)"
        assert text == path.read_text(encoding="utf-8"), f"{path.name} differs from the golden file"


def cell(rt, block, row, column):
    return next(
        c
        for c in rt.cells
        if c.block.id == block and c.row.label == row and c.column.label == column
    )


def test_table1_semantics():
    rt = table1()
    c = cell(rt, "chess-IR", "MATR", "Chess→Fire")  # seeds: 0.41 and 0.43
    assert c.status == "ok" and c.n == 2
    assert c.ours == pytest.approx(0.42) and c.std == pytest.approx(math.sqrt(2) * 0.01)
    assert c.diff == pytest.approx(0.42 - 0.455)
    avg = cell(
        rt, "chess-RR", "MATR", "AVG†"
    )  # unseen scenes only: k = 1..6 -> mean of (0.51..0.56, 0.55..0.60)
    assert avg.ours == pytest.approx((0.535 + 0.575) / 2)
    assert cell(rt, "office-IR", "MATR", "Office→Stairs").note.startswith(
        "n/a: scene `stairs` is not in the record"
    )
    assert cell(rt, "office-IR", "MATR", "AVG†").status == "n/a"
    single = cell(rt, "office-IR", "MATR", "Office→Chess")
    assert single.n == 1 and single.note.startswith("1 of 2 seeds; not run: no record yet")
    kitchen = cell(rt, "kitchen-IR", "MATR", "Kitchen→Fire")
    assert kitchen.status == "failed" and kitchen.note == "failed: RuntimeError: boom"
    assert (
        cell(rt, "chess-IR", "+BPnPNet", "Chess→Fire").note
        == "not run: no record yet (`mincd-bench table 1` runs it)"
    )
    assert cell(rt, "chess-IR", "P2-Net", "Chess→Fire").status == "none"
    oracle = cell(rt, "chess-IR", "Oracle (GT + 1 px noise)", "Chess→Fire")
    assert oracle.status == "ok" and not oracle.best and oracle.paper is None
    md = rt.to_markdown()
    assert "synthetic stand-in `synthetic`" in md and "profile `smoke`" in md and "seeds 0, 1" in md
    assert "CPU (2 cores), torch 0.0-test" in md and "git: 0123456789ab" in md
    assert "| MATR · paper | 0.761 |" in md and "**1.000**" in md  # the paper's own bold


def test_best_is_marked_along_the_method_axis():
    rt = table6()
    ir = [c for c in rt.cells if c.row.label == "IR" and c.best]
    assert [c.column.label for c in ir] == ["L_corr+L_key+L_Chamfer"]
    gain = cell(rt, "losses", "IR", "Gain")  # (0.55 - 0.45) in percentage points
    assert gain.ours == pytest.approx(10.0) and gain.diff == pytest.approx(10.0 - 9.4)
    assert "↑ 10.0%" in rt.to_markdown()
    rt4 = table4()
    rr = [c.column.label for c in rt4.cells if c.row.label == "RR@0.1" and c.best]
    assert rr == []  # one method of ours only (the oracle is a reference): nothing to compare


def test_no_best_when_every_method_ties():
    plan, env = setup_table(1, (0,))
    records = dict(
        [
            rec(plan, "matr", "chess", "", 0, metrics(SEVEN, 0.40, 0.0, step=0.0)),
            rec(plan, "mincd", "chess", "", 0, metrics(SEVEN, 0.50, 0.0, step=0.0)),
        ]
    )
    rt = render_table(plan, records, {}, env, measurements={})
    rr = [c for c in rt.cells if c.block.id == "chess-RR" and c.status == "ok"]
    assert len(rr) == 16 and not any(c.best for c in rr)  # RR 0 for both methods: no bold anywhere
    ir = [c for c in rt.cells if c.block.id == "chess-IR" and c.best]
    assert len(ir) == 8 and {c.row.label for c in ir} == {"+MinCD-Net"}
    assert "**0.000**" not in rt.to_markdown()


def test_table8_units_and_bench():
    rt = table8()
    assert cell(rt, "efficiency", "Baseline", "Param/M").ours == pytest.approx(1.234567)
    rr = cell(
        rt, "efficiency", "+MinCD-Net", "RR"
    )  # mean of k = 0,1,2,4,5,6 -> 0.66 + 0.03 (k avg 3)
    assert rr.ours == pytest.approx(69.0) and rr.diff == pytest.approx(69.0 - 64.7)
    assert cell(rt, "efficiency", "+MinCD-Net", "Runtime/ms").note.startswith(
        "not run: run `make bench`"
    )
    assert (
        cell(rt, "efficiency", "+BPnPNet", "RR").note
        == "not run: no record yet (`mincd-bench table 8` runs it)"
    )
    assert "CPU x2 (matr.json)" in rt.to_markdown()


def test_files_are_written_with_a_png(tmp_path):
    paths = write_table(table4(), tmp_path / "tables")
    assert [p.name for p in paths] == ["table4.csv", "table4.md", "table4.png"]
    assert paths[2].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[2].stat().st_size > 5000
    assert not list((tmp_path / "tables").glob(".*tmp"))


def test_measurements_read_the_matr_benchmark_and_the_plain_shape(tmp_path):
    import json

    from mincd_bench.bench.reporting.measurements import load_measurements

    (tmp_path / "matr.json").write_text(
        json.dumps(
            {
                "meta": {"cpus": 2, "cuda": False},
                "results": [
                    {
                        "profile": "cpu",
                        "step_s": 0.8124,
                        "parameters": {"total": 1234567, "image_backbone": 5},
                        "peak_rss_mib": 950.5,
                    }
                ],
            }
        )
    )
    (tmp_path / "variants.json").write_text(
        json.dumps({"methods": {"mincd": {"cpu": {"train_step_ms": 900.0}}}})
    )
    (tmp_path / "pnp.json").write_text(json.dumps({"epnp": {"forward_ms": 3.0}}))
    (tmp_path / "broken.json").write_text("{")
    m = load_measurements(tmp_path)
    assert set(m) == {("matr", "cpu"), ("mincd", "cpu")}
    assert m[("matr", "cpu")]["train_step_ms"] == pytest.approx(812.4)
    assert m[("matr", "cpu")]["params"] == 1234567 and m[("matr", "cpu")]["peak_memory_mb"] == 950.5
    assert (
        m[("matr", "cpu")]["device"] == "CPU x2, peak RSS"
        and m[("mincd", "cpu")]["file"] == "variants.json"
    )


def test_caption_says_where_the_learned_weights_started():
    plan, env = setup_table(1, (0,))
    trunk = {"from": "results/trunk/matr-cpu.pt", "sha256": "ab" * 32}
    pairs = [
        rec(plan, "matr", "chess", "", 0, metrics(SEVEN, 0.40, 0.5)),
        rec(plan, "mincd", "chess", "", 0, metrics(SEVEN, 0.50, 0.5)),
    ]
    for _, r in pairs:
        r.data["init"] = dict(trunk)
    text = render_table(plan, dict(pairs), {}, env, measurements={}).to_markdown()
    assert (
        "**Initialisation** — MATR weights from the trunk `results/trunk/matr-cpu.pt` (sha256 "
        "abababababab), then fine-tuned (the same for every learned method)."
    ) in text
    pairs[1][1].data["init"] = {"from": "scratch", "sha256": None}
    text = render_table(plan, dict(pairs), {}, env, measurements={}).to_markdown()
    assert (
        "**Initialisation** — MATR weights from the trunk `results/trunk/matr-cpu.pt` (sha256 "
        "abababababab), then fine-tuned; from scratch." in text
    )
    for (_, r), lr in zip(pairs, (1e-5, 1e-4), strict=False):  # records since the lr is kept say it
        r.data["init"] = {**r.data["init"], "lr": lr}
    text = render_table(plan, dict(pairs), {}, env, measurements={}).to_markdown()
    assert (
        "**Initialisation** — MATR weights from the trunk `results/trunk/matr-cpu.pt` (sha256 "
        "abababababab), then fine-tuned at lr 1e-05; from scratch at lr 0.0001." in text
    )
