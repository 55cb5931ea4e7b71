"""`mincd-bench compare` end to end on the smoke profile, from run outputs made here (records and
saved correspondences of Table 1's office runs, each pair scored with a pose set by hand, so the
successes are known): exactly the CSV columns and JSON keys, the known paired differences, identical
files on a rerun, one `error:` line for a missing run, and per-pair values checked against the
record."""

import csv
import json

import numpy as np
import pytest

from mincd_bench.bench.reporting.compare import CSV_COLUMNS, nonzero_share, pair_rows, plan_runs
from mincd_bench.bench.reporting.plan import Environment
from mincd_bench.bench.reporting.records import RunRecord, record_path, run_dir, write_record
from mincd_bench.cli import main
from mincd_bench.metrics.correspondences import RunCorrespondences, ScoreSettings
from mincd_bench.metrics.protocol import aggregate
from tests.bench.test_rescore import EVAL, pair

METHODS = ("matr", "diffpnp", "bpnp", "mincd")
SEEDS = (0, 1)
# per test pair (12: 6 per scene), the translation error (m) of the pose each method's test scored;
# nan: the pose failed. RMSE = that error exactly (no rotation error).
OFFSETS = {
    "matr": [0, 0, 0, 0.07, 0.07, 0.07, 0.5, 0.5, 0.5, np.nan, np.nan, np.nan],
    "diffpnp": [
        0,
        0,
        0,
        0.07,
        0.07,
        0.07,
        0.5,
        0.5,
        0.5,
        np.nan,
        np.nan,
        np.nan,
    ],  # the control's successes
    "bpnp": [0, 0.07, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, np.nan, np.nan, np.nan],  # fewer
    "mincd": [
        0,
        0,
        0,
        0.07,
        0.07,
        0.07,
        0.07,
        0.07,
        0.07,
        np.nan,
        np.nan,
        np.nan,
    ],  # 3 more at 0.1 m
}
OUTLIERS = {"matr": 0.5, "diffpnp": 0.4, "bpnp": 0.6, "mincd": 0.3, "matr_sn": 0.35}
# MATR+SN (the paper's inputs, MATR's losses): two more successes at 0.1 m than MATR
OFFSETS["matr_sn"] = [0, 0, 0, 0.07, 0.07, 0.07, 0.07, 0.07, 0.5, np.nan, np.nan, np.nan]


def make_run(spec, method, seed):
    pairs = []
    for k, offset in enumerate(OFFSETS[method]):
        scene = ("chess", "office")[k // 6]
        p = pair(
            f"{scene}/seq-01/{k:06d}",
            scene,
            OUTLIERS[method] + 0.05 * seed + 0.025 * (k % 3 if method == "mincd" else k % 2),
            seed=100 * seed + k,
            n=40,
        )
        pose = p.cloud_to_camera.copy()
        if np.isnan(offset):
            pose[:] = np.nan
        else:
            pose[0, 3] += offset
        p.own_pose = pose
        pairs.append(p)
    settings = ScoreSettings.from_eval(EVAL)
    per_scene, mean = aggregate(
        [p.score(settings) for p in pairs], EVAL["fmr_threshold"], tuple(EVAL["rr_thresholds"])
    )
    record = RunRecord(
        spec,
        per_scene,
        mean,
        config={"eval": dict(EVAL)},
        git_commit="0" * 12,
        hardware={"platform": "test"},
        created="2000-01-01T00:00:00+00:00",
        correspondences=RunCorrespondences(pairs, {"method": method, "eval": dict(EVAL)}),
    )
    write_record(record)
    return record


@pytest.fixture()
def office_runs(results_dir):
    planned = plan_runs("office", METHODS[1:], SEEDS, Environment(profile="smoke", seeds=SEEDS))
    return {key: make_run(run.spec, *key) for key, run in planned.items()}


def test_compare_writes_exactly_the_columns_and_keys_and_a_rerun_the_same_bytes(
    office_runs, results_dir, capsys
):
    assert main(["compare", "--train", "office", "--profile", "smoke"]) == 0
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if not line.startswith("wrote ")]
    assert all(len(line) <= 80 for line in table), max(table, key=len)
    print(out)
    folder = results_dir / "bench" / "comparison"
    csv_path, json_path = folder / "office.csv", folder / "office.json"
    rows = list(csv.DictReader(csv_path.open()))
    assert (
        tuple(rows[0])
        == CSV_COLUMNS
        == ("method", "seed", "scene", "pair", "IR", "RMSE", "RR@0.05", "RR@0.1")
    )
    assert len(rows) == len(METHODS) * len(SEEDS) * 12
    assert [r["method"] for r in rows[::24]] == list(METHODS)
    matr0 = [r for r in rows if r["method"] == "matr" and r["seed"] == "0"]
    assert [float(r["RMSE"]) for r in matr0][:9] == pytest.approx(
        [0, 0, 0, 0.07, 0.07, 0.07, 0.5, 0.5, 0.5], abs=1e-12
    )
    assert [r["RMSE"] for r in matr0][9:] == ["inf"] * 3  # failed poses
    assert [r["RR@0.05"] for r in matr0] == ["1"] * 3 + ["0"] * 9
    assert [r["RR@0.1"] for r in matr0] == ["1"] * 6 + ["0"] * 6
    assert float(matr0[3]["RMSE"]) == pytest.approx(0.07, abs=1e-12)

    body = json.loads(json_path.read_text())
    assert {"test_pairs", "seeds", "methods", "mincd_losses_nonzero_share"} <= set(body)
    assert (
        body["test_pairs"] == 12
        and body["seeds"] == [0, 1]
        and list(body["methods"]) == ["bpnp", "diffpnp", "mincd"]
    )
    for m in ("diffpnp", "bpnp", "mincd"):
        assert {
            "delta_IR",
            "delta_IR_ci",
            "delta_RR@0.1",
            "delta_RR@0.1_ci",
            "mcnemar_p",
            "resolved",
            "delta_RR@0.05",
            "delta_RR@0.05_ci",
            "mcnemar_p_RR@0.05",
            "per_seed",
            "seed_range",
        } <= set(body["methods"][m])
    mincd = body["methods"]["mincd"]
    assert mincd["delta_RR@0.1"] == 0.25 and mincd["mcnemar_p"] == pytest.approx(
        0.25, rel=1e-12
    )  # b=3, c=0
    assert mincd["discordant"]["RR@0.1"] == {"method_only": 3, "control_only": 0}
    assert (
        mincd["delta_RR@0.05"] == 0.0
        and mincd["mcnemar_p_RR@0.05"] == 1.0
        and not mincd["resolved_RR@0.05"]
    )
    assert mincd["resolved"] == (mincd["delta_RR@0.1_ci"][0] > 0)
    assert body["methods"]["diffpnp"]["delta_RR@0.1"] == 0.0 and body["methods"]["diffpnp"][
        "delta_RR@0.1_ci"
    ] == [0, 0]
    # ΔIR: the mean over pairs of the seed-averaged per-pair differences, from the CSV itself
    ir = {(r["method"], r["seed"], r["pair"]): float(r["IR"]) for r in rows}
    want = np.mean(
        [
            np.mean([ir[("mincd", s, p)] - ir[("matr", s, p)] for s in "01"])
            for p in [r["pair"] for r in matr0]
        ]
    )
    assert mincd["delta_IR"] == pytest.approx(want, abs=1e-11)
    assert mincd["delta_IR_ci"][0] < mincd["delta_IR"] < mincd["delta_IR_ci"][1]
    assert set(mincd["per_seed"]) == {"0", "1"}
    assert body["mincd_losses_nonzero_share"] is None  # these records have no training_stats

    first = (csv_path.read_bytes(), json_path.read_bytes())
    assert main(["compare", "--train", "office", "--profile", "smoke"]) == 0
    assert (
        csv_path.read_bytes(),
        json_path.read_bytes(),
    ) == first  # a rerun regenerates identical files
    other = results_dir / "elsewhere"
    assert main(["compare", "--train", "office", "--profile", "smoke", "--out", str(other)]) == 0
    assert ((other / "office.csv").read_bytes(), (other / "office.json").read_bytes()) == first


def test_a_missing_run_is_one_error_line_naming_the_run_to_do(office_runs, capsys):
    spec = office_runs[("bpnp", 1)].spec
    record_path(spec).unlink()
    assert main(["compare", "--train", "office", "--profile", "smoke"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: compare --train office: expected a run record of every method and seed; 1 missing, "
        "make them with `mincd-bench run --method bpnp --train office --seed 1 --profile smoke` "
        "(or pass --run-missing)"
    ]
    assert (
        main(["compare", "--train", "office", "--profile", "smoke", "--seeds", "1"]) == 0
    )  # seed 0 alone is there


def test_per_pair_values_must_reproduce_the_record(office_runs):
    spec = office_runs[("matr", 0)].spec
    rows = pair_rows(run_dir(spec))
    assert [r.pair for r in rows][:2] == ["chess/seq-01/000000", "chess/seq-01/000001"]
    body = json.loads(record_path(spec).read_text())
    body["metrics"]["office"]["RR@0.1"] = 0.5  # not what its pairs give (0)
    record_path(spec).write_text(json.dumps(body))
    with pytest.raises(
        Exception,
        match="expected the saved correspondences to reproduce the record's RR@0.1 of office",
    ):
        pair_rows(run_dir(spec))


def test_nonzero_share_is_read_from_the_record(tmp_path):
    path = tmp_path / "record.json"
    path.write_text(json.dumps({"training_stats": {"mincd_losses_nonzero_share": 0.97}}))
    assert nonzero_share(path) == 0.97
    path.write_text(json.dumps({"training_stats": {}}))
    assert nonzero_share(path) is None


def test_mincd_is_also_compared_with_the_control_of_its_own_inputs(results_dir, capsys):
    """With MATR+SN in the comparison, +MinCD-Net is also set against it on the same pairs: its
    own modules and losses, the inputs set apart (``matched``)."""
    planned = plan_runs(
        "office", ("mincd", "matr_sn"), SEEDS, Environment(profile="smoke", seeds=SEEDS)
    )
    for key, run in planned.items():
        make_run(run.spec, *key)
    args = ["compare", "--train", "office", "--profile", "smoke", "--methods", "mincd,matr_sn"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "+MinCD-Net" in out and "vs MATR+SN" in out
    body = json.loads((results_dir / "bench" / "comparison" / "office.json").read_text())
    matched = body["matched"]["mincd"]
    assert matched["control"] == "matr_sn"
    # one more success at 0.1 m (pair 8) and none fewer: b = 1, c = 0 in both seeds
    assert matched["discordant"]["RR@0.1"] == {"method_only": 1, "control_only": 0}
    assert matched["delta_RR@0.1"] == pytest.approx(1 / 12, abs=1e-12)
    rows = list(csv.DictReader((results_dir / "bench" / "comparison" / "office.csv").open()))
    ir = {(r["method"], r["seed"], r["pair"]): float(r["IR"]) for r in rows}
    pairs = sorted({r["pair"] for r in rows})
    want = np.mean(
        [np.mean([ir[("mincd", s, p)] - ir[("matr_sn", s, p)] for s in "01"]) for p in pairs]
    )
    assert matched["delta_IR"] == pytest.approx(want, abs=1e-11)
    assert body["methods"]["mincd"]["delta_RR@0.1"] == pytest.approx(3 / 12, abs=1e-12)
