"""`rescore`: a run's metrics again from its saved correspondences. With the record's own RANSAC
settings it reproduces the record exactly; with one RANSAC iteration the pairs with 70 % outliers
no longer register while the clean ones still do; bad input is one line and exit 2."""

import json

import numpy as np
import pytest

from mincd_bench.bench.reporting.records import (
    RunRecord,
    RunSpec,
    correspondences_path,
    record_path,
    write_record,
)
from mincd_bench.bench.reporting.rescore import rescore, rescore_path
from mincd_bench.cli import main
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, make_transform, project
from mincd_bench.metrics.correspondences import (
    PairCorrespondences,
    RunCorrespondences,
    ScoreSettings,
)
from mincd_bench.metrics.protocol import aggregate
from mincd_bench.metrics.registration import FragmentMoments
from tests.bench.fakes import fake_record
from tests.metrics.test_registration import K, rot_z

EVAL = {
    "ir_threshold": 0.05,
    "ransac_iterations": 2000,
    "ransac_reprojection_px": 1.0,
    "ransac_seed": 0,
    "fmr_threshold": 0.1,
    "rr_thresholds": [0.05, 0.1],
    "pir_acceptance_overlap": 0.3,
}


def pair(pid, scene, outliers, seed, n=120):
    """Exact GT correspondences, the first ``outliers`` share of them moved to random pixels."""
    rng = np.random.default_rng(seed)
    gt = make_transform(rot_z(7.0), np.array([0.1, -0.05, 0.2]))
    cam = np.stack([rng.uniform(-1, 1, n), rng.uniform(-0.8, 0.8, n), rng.uniform(2, 4, n)], 1)
    points = apply_transform(cam, np.linalg.inv(gt))
    pixels, z = project(cam, K)
    bad = int(round(outliers * n))
    pixels[:bad] = rng.uniform([0, 0], [64, 48], (bad, 2))
    return PairCorrespondences(
        pid,
        scene,
        "d",
        points,
        pixels,
        np.ones(n, np.float16),
        z,
        K,
        gt,
        FragmentMoments.of(points),
        float("nan"),
        None,
        np.full((4, 4), np.nan),
        np.zeros((48, 64), np.uint8),
        (48, 64),
        points[:50].astype(np.float16),
    )


def run_of_four_pairs(method="matr"):
    """Four pairs in two scenes (one clean, one with 70 % outliers each) and the record their test
    gives."""
    pairs = [
        pair("a/0", "a", 0.0, 0),
        pair("a/1", "a", 0.7, 1),
        pair("b/0", "b", 0.0, 2),
        pair("b/1", "b", 0.7, 3),
    ]
    scored = []
    for p in pairs:
        scored.append(p.score(ScoreSettings.from_eval(EVAL)))
    per_scene, mean = aggregate(scored, EVAL["fmr_threshold"], tuple(EVAL["rr_thresholds"]))
    spec = RunSpec(method, ("a",), (), data="synthetic", profile="smoke")
    corr = RunCorrespondences(pairs, {"method": method, "eval": dict(EVAL)})
    return RunRecord(spec, per_scene, mean, config={"eval": dict(EVAL)}, correspondences=corr)


def test_the_records_settings_reproduce_it_exactly_and_one_iteration_loses_the_noisy_pairs():
    record = run_of_four_pairs()
    corr = record.correspondences
    assert record.mean["RR@0.05"] == 1.0 and record.mean["IR"] == pytest.approx(
        0.65
    )  # (1 + 0.3) / 2
    same = rescore(record, corr)
    assert json.dumps(same.metrics, sort_keys=True) == json.dumps(record.metrics, sort_keys=True)
    assert json.dumps(same.mean, sort_keys=True) == json.dumps(record.mean, sort_keys=True)
    assert same.settings == same.record_settings

    one = rescore(record, corr, iterations=1)
    assert (
        one.settings["ransac_iterations"] == 1 and one.record_settings["ransac_iterations"] == 2000
    )
    for scene in (
        "a",
        "b",
    ):  # the clean pair registers from any 4 of its matches, the noisy one not
        assert one.metrics[scene]["RR@0.05"] == 0.5 and one.metrics[scene]["RR@0.1"] == 0.5
        assert (
            one.metrics[scene]["IR"] == record.metrics[scene]["IR"]
        )  # IR does not depend on RANSAC
        assert one.metrics[scene]["RRE"] == pytest.approx(
            0.0, abs=1e-6
        )  # the registered pair: exact pose
    assert one.mean["RR@0.05"] == 0.5 and one.mean["pairs"] == 4.0


def test_a_methods_own_metrics_and_pose_are_carried_over():
    record = run_of_four_pairs("mincd")
    for scene, m in record.metrics.items():
        m["key_precision"] = 0.25 if scene == "a" else 0.75
    record.mean["key_precision"] = 0.5
    noisy = record.correspondences.pairs[1]
    noisy.own_pose = noisy.estimate.copy()  # a pose head: RANSAC settings do not apply to this pair
    out = rescore(record, record.correspondences, iterations=1)
    assert out.carried == ["key_precision"] and out.own_pose_pairs == 1
    assert out.metrics["a"]["key_precision"] == 0.25 and out.mean["key_precision"] == 0.5
    assert out.metrics["a"]["RR@0.05"] == 1.0 and out.metrics["b"]["RR@0.05"] == 0.5


def test_bad_settings_and_foreign_files_are_input_errors():
    record = run_of_four_pairs()
    with pytest.raises(InputError, match="--ransac-iterations 0: expected an integer >= 1"):
        rescore(record, record.correspondences, iterations=0)
    with pytest.raises(InputError, match="--reprojection-px nan: expected a finite number"):
        rescore(record, record.correspondences, reprojection_px=float("nan"))
    record.correspondences.meta["run_id"] = "someone-else"
    with pytest.raises(InputError, match="found those of someone-else"):
        rescore(record, record.correspondences)


def test_cli_writes_beside_the_record_and_never_over_it(results_dir, capsys):
    record = run_of_four_pairs()
    write_record(record)
    assert correspondences_path(record.spec).is_file()
    original = record_path(record.spec).read_bytes()
    assert main(["rescore", record.run_id, "--ransac-iterations", "1"]) == 0
    out = capsys.readouterr().out
    assert "RANSAC 1 iterations, 1 px, seed 0 (the record's: 2000, 1 px, seed 0)" in out
    written = rescore_path(
        record_path(record.spec).parent,
        {"ransac_iterations": 1, "ransac_reprojection_px": 1.0, "ransac_seed": 0},
    )
    assert written.name == "rescored-ransac1-px1-seed0.json" and f"wrote {written}" in out
    body = json.loads(written.read_text())
    assert body["mean"]["RR@0.05"] == 0.5 and body["run_id"] == record.run_id
    assert record_path(record.spec).read_bytes() == original
    # the run folder or its record.json name the run too
    assert main(["rescore", str(record_path(record.spec))]) == 0
    same = json.loads(
        rescore_path(
            written.parent,
            {"ransac_iterations": 2000, "ransac_reprojection_px": 1.0, "ransac_seed": 0},
        ).read_text()
    )
    assert json.dumps(same["mean"], sort_keys=True) == json.dumps(
        record.mean, sort_keys=True
    )  # NaN-aware


@pytest.mark.parametrize(
    "args, where",
    [
        (["--ransac-iterations", "0"], "error: --ransac-iterations 0: expected an integer >= 1"),
        (
            ["--reprojection-px", "-1"],
            "error: --reprojection-px -1: expected a finite number of pixels > 0",
        ),
    ],
)
def test_cli_bad_values_exit_2_with_one_line(results_dir, capsys, args, where):
    record = run_of_four_pairs()
    write_record(record)
    assert main(["rescore", record.run_id, *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(where) and err.count("\n") == 1


def test_cli_run_without_correspondences_or_unknown_run_exits_2(results_dir, capsys):
    record = fake_record(RunSpec("matr", ("a",), (), data="synthetic", profile="smoke"))
    write_record(record)  # a record of before correspondences were saved
    assert main(["rescore", record.run_id]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: {correspondences_path(record.spec)}: expected the run's saved correspondences (a "
        f"run tested before they were saved has none: run it again with --force)\n"
    )
    assert main(["rescore", "no-such-run"]) == 2
    assert capsys.readouterr().err.startswith("error: no-such-run: expected a run id")
