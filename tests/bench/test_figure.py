"""End to end on the smoke profile: a learned run's and the oracle's tests save their
correspondences, `rescore` with the record's settings gives the record's metrics exactly, and
`figure` draws every correspondence at its pixel in its inlier / outlier colour."""

import json

import numpy as np
from PIL import Image

from mincd_bench.bench.reporting.figure import (
    INLIER,
    MARKER_RADIUS,
    NO_DEPTH,
    OUTLIER,
    FigureRun,
    default_pairs,
    draw_figure,
    match_classes,
    panel_pixel,
    scale_of,
)
from mincd_bench.bench.reporting.records import (
    RunSpec,
    correspondences_path,
    read_record,
    record_path,
    training_dir,
    write_record,
)
from mincd_bench.bench.reporting.rescore import rescore_run
from mincd_bench.bench.running.execute import execute_oracle, train_and_test
from mincd_bench.cli import main
from mincd_bench.metrics.correspondences import RunCorrespondences

COLOURS = {0: INLIER, 1: OUTLIER, 2: NO_DEPTH}


def isolated(xy: np.ndarray) -> np.ndarray:
    """Markers no other marker can cover the centre of (drawn discs reach MARKER_RADIUS px)."""
    d = np.abs(xy[:, None, :] - xy[None, :, :]).max(axis=2)
    np.fill_diagonal(d, 10**6)
    return d.min(axis=1, initial=10**6) > MARKER_RADIUS


def test_saved_correspondences_rescore_exactly_and_draw(tiny_prepared, results_dir, tmp_path):
    matr = RunSpec(
        "matr",
        ("chess",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("train.epochs=1",),
    )
    learned = train_and_test(matr, training_dir(matr), progress=False)
    oracle = execute_oracle(
        RunSpec(
            "oracle",
            (),
            (),
            data=str(tiny_prepared),
            profile="smoke",
            overrides=("oracle.noise_px=0.0", "oracle.outliers=0.5"),
        ),
        progress=False,
    )
    for record in (learned, oracle):
        write_record(record)
        corr = RunCorrespondences.load(correspondences_path(record.spec))
        assert (
            corr.meta["run_id"] == record.run_id and corr.meta["eval"]["ransac_iterations"] == 500
        )  # smoke
        assert (
            len(corr.pairs) == record.mean["pairs"] == 4
        )  # smoke: 2 test pairs per scene, 2 scenes
        assert [p.scene for p in corr.pairs] == ["chess", "chess", "office", "office"]
        assert (
            json.loads(record_path(record.spec).read_text()).get("correspondences") is None
        )  # not in the JSON
        result, path = rescore_run(record_path(record.spec).parent)
        assert (
            path.name == "rescored-ransac500-px0.8-seed0.json"
        )  # smoke: the paper's 8 px at 64 wide
        assert json.dumps(result.metrics, sort_keys=True) == json.dumps(
            record.metrics, sort_keys=True
        )
        assert json.dumps(result.mean, sort_keys=True) == json.dumps(
            read_record(record_path(record.spec)).mean, sort_keys=True
        )

    runs = [
        FigureRun(r.spec.method, r.run_id, RunCorrespondences.load(correspondences_path(r.spec)))
        for r in (learned, oracle)
    ]
    pairs = default_pairs(runs, 2)
    assert pairs == ["chess/seq-02/000000", "office/seq-02/000000"]  # one scene after another
    out = tmp_path / "fig.png"
    assert (
        main(
            ["figure", learned.run_id, oracle.run_id, "--pairs", ",".join(pairs), "--out", str(out)]
        )
        == 0
    )
    _, layout = draw_figure(runs, pairs, tmp_path / "again.png")
    png = np.asarray(Image.open(out).convert("RGB"))
    assert png.shape[1::-1] == layout.size
    seen = {0: 0, 1: 0, 2: 0}
    for row, pid in enumerate(pairs):
        for col, run in enumerate(runs):
            pair = run.correspondences.pair(pid)
            assert scale_of(pair) == 5  # 64 px wide thumbnails at 320 px
            classes = match_classes(pair, run.ir_threshold)
            xy = panel_pixel(layout, row, col, pair, pair.pixels)
            keep = isolated(xy)
            for (x, y), c in zip(xy[keep], classes[keep], strict=False):
                assert tuple(png[y, x]) == COLOURS[c]
                seen[c] += 1
    assert seen[0] > 0 and seen[1] > 0  # the oracle's half of outliers: both colours were checked


def test_unknown_pairs_are_input_errors_and_a_missing_pair_is_a_blank_panel(tmp_path):
    import pytest

    from mincd_bench.errors import InputError
    from tests.bench.test_rescore import run_of_four_pairs

    full = run_of_four_pairs().correspondences
    part = RunCorrespondences([p for p in full.pairs if p.scene == "a"], dict(full.meta))
    runs = [FigureRun("all", "r1", full), FigureRun("part", "r2", part)]
    with pytest.raises(InputError, match="--pairs zz: expected a test pair of the runs"):
        draw_figure(runs, ["zz"], tmp_path / "x.png")
    assert default_pairs(runs) == ["a/0", "a/1"]  # only the pairs both runs have
    path, layout = draw_figure(runs, ["a/0", "b/0"], tmp_path / "f.png")
    png = np.asarray(Image.open(path).convert("RGB"))
    x0, y0 = layout.origin(1, 1)  # b/0 is not a test pair of `part`: its cell stays white
    assert (png[y0 + 20 : y0 + layout.cell_h, x0 : x0 + layout.cell_w] == 255).all()
    clean = full.pair("b/0")
    xy = panel_pixel(layout, 1, 0, clean, clean.pixels)
    left, top = layout.origin(1, 0)
    inside = (
        (xy[:, 0] >= left)
        & (xy[:, 0] < left + layout.cell_w)
        & (xy[:, 1] >= top)
        & (xy[:, 1] < top + layout.cell_h)
    )
    keep = isolated(xy) & inside
    assert keep.any() and all(
        tuple(png[y, x]) == INLIER for x, y in xy[keep]
    )  # exact matches: all inliers


def test_a_table_setting_names_its_runs(results_dir, capsys, tmp_path):
    from dataclasses import replace

    from mincd_bench.bench.reporting.figure import table_setting_runs
    from mincd_bench.bench.reporting.plan import Environment, RunKey, plan_table
    from mincd_bench.bench.reporting.specs import load_table
    from tests.bench.test_rescore import run_of_four_pairs

    env = Environment(profile="smoke", seeds=(0,))
    plan = plan_table(load_table(1), env)
    matr = plan.runs[RunKey("matr", "chess", "", 0)].spec
    oracle = plan.runs[RunKey("oracle", "chess", "gt_1px", 0)].spec
    for spec in (oracle, matr):  # written in any order: the figure keeps the table's
        write_record(replace(run_of_four_pairs(), spec=spec))
    assert table_setting_runs(1, "chess", env) == [(matr.run_id, ""), (oracle.run_id, "gt_1px")]
    out = tmp_path / "t1.png"
    assert (
        main(
            [
                "figure",
                "--table",
                "1",
                "--setting",
                "chess",
                "--profile",
                "smoke",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert capsys.readouterr().out == f"wrote {out} (3 pairs x 2 runs)\n"
    assert main(["figure", "--table", "1", "--setting", "nowhere", "--profile", "smoke"]) == 2
    assert capsys.readouterr().err.startswith(
        "error: --setting nowhere: expected a setting of table 1: chess, "
    )
    assert main(["figure", "--table", "1"]) == 2
    assert main(["figure"]) == 2
    assert (
        capsys.readouterr().err.splitlines()[-1]
        == "error: RUN: expected run ids (or --table N --setting S)"
    )
