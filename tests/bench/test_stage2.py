"""Stage 2 of the comparison (config.stage2_schedule, the interval sampler) and committed stage-2
weights (bench/running/stage2.py): resolved alike for every method, reused by `run`, fp32-vs-fp16
check."""

from __future__ import annotations

import json

import pytest
import torch

from mincd_bench.bench.reporting.records import RunSpec, config_digest
from mincd_bench.bench.running.stage2 import (
    compare_tests,
    find_committed,
    key_mismatch,
    load_weights,
    portable,
    save_weights,
    weight_key,
    weights_path,
)
from mincd_bench.config import ROOT, identity, load_config
from mincd_bench.data.datamodule import IntervalSampler
from mincd_bench.errors import InputError
from mincd_bench.methods import PAPER_NAMES, method_class

LEARNED = [
    m for m in PAPER_NAMES if m != "oracle"
]  # matr, diffpnp, bpnp, mincd (+ matr_sn where registered)


def test_stage2_gives_every_method_the_same_schedule_with_its_own_losses_on_from_step_0():
    cfg = load_config(
        "cpu", ["stage2.enabled=true", "stage2.steps=600", "stage2.val_every=150", "stage2.lr=3e-5"]
    )
    assert (cfg.train.epochs, cfg.train.max_steps_per_epoch) == (4, 150)
    assert (cfg.train.trunk_lr, cfg.train.lr, cfg.train.lr_gamma) == (3e-5, 1e-4, 1.0)
    assert (
        cfg.mincd.epochs_factor,
        cfg.mincd.warmup_share,
        cfg.bpnp.warmup_share,
        cfg.diffpnp.start_epoch,
    ) == (1.0, 0.0, 0.0, 0)
    for key in LEARNED:
        model = method_class(key)(cfg)
        assert (key, model.num_epochs(), model.own_losses_from()) == (key, 4, 0)
    # every interval is eligible for the best checkpoint: no INELIGIBLE_OFFSET from epoch 0 on
    from mincd_bench.methods.base import selection_score

    assert selection_score({"RR@0.05": 0.5, "IR": 0.2}, "RR@0.05", eligible=0 >= 0) == 0.5 + 2e-4
    # without stage 2, MinCD keeps the paper's warm-up (16 epochs, own losses from 8)
    plain = method_class("mincd")(load_config("cpu", ["stage2.enabled=false"]))
    assert (plain.num_epochs(), plain.own_losses_from()) == (16, 8)


def test_stage2_nulls_resolve_to_the_papers_second_half():
    cfg = load_config("paper", ["stage2.enabled=true"])
    assert cfg.train.epochs == 20 and cfg.train.max_steps_per_epoch is None
    assert (
        cfg.stage2.lr == pytest.approx(1e-4 * 0.95**20)
        and cfg.train.trunk_lr == cfg.stage2.lr == cfg.train.lr
    )
    assert cfg.train.lr_gamma == 0.95


def test_a_disabled_stage2_leaves_run_ids_alone_and_bad_budgets_are_errors():
    off = ["stage2.enabled=false"]
    assert "stage2" not in identity(load_config("cpu", off))
    assert config_digest(load_config("cpu", off + ["stage2.steps=400"])) == config_digest(
        load_config("cpu", off)
    )
    assert config_digest(load_config("cpu")) != config_digest(load_config("cpu", off))  # cpu: on
    assert config_digest(load_config("cpu", ["stage2.steps=400"])) != config_digest(
        load_config("cpu")
    )
    with pytest.raises(
        InputError, match="expected a multiple of stage2.val_every \\(200\\), found 500"
    ):
        load_config("cpu", ["stage2.steps=500"])
    with pytest.raises(InputError, match="stage2.val_every"):
        load_config("paper", ["stage2.enabled=true", "stage2.val_every=10"])


def test_the_interval_sampler_streams_permutations_across_intervals():
    s = IntervalSampler(5, 3, seed=0)
    first_two_passes = [i for e in range(4) for i in s.indices(e)][:10]
    assert sorted(first_two_passes[:5]) == [0, 1, 2, 3, 4] and sorted(first_two_passes[5:]) == [
        0,
        1,
        2,
        3,
        4,
    ]
    assert s.indices(0) == [2, 4, 3] and s.indices(1) == [
        0,
        1,
        1,
    ]  # seeded: the same for every method
    s.set_epoch(1)
    assert list(s) == [0, 1, 1] and len(s) == 3
    assert IntervalSampler(5, 3, seed=1).indices(0) != s.indices(0)


def _summary(outcomes: dict[str, tuple[float, int]], mean_ir: float) -> dict:
    return {
        "mean": {"IR": mean_ir, "RR@0.05": sum(o[1] for o in outcomes.values()) / len(outcomes)},
        "pairs": {p: {"IR": ir, "RMSE": 0.01, "RR@0.05": ok} for p, (ir, ok) in outcomes.items()},
    }


def test_compare_tests_unchanged_only_when_outcomes_and_printed_means_agree():
    a = _summary({"p0": (0.2, 1), "p1": (0.1, 0)}, 0.15)
    same = compare_tests(a, _summary({"p0": (0.2004, 1), "p1": (0.1, 0)}, 0.1502))
    assert (
        same["unchanged"]
        and same["max_abs_pair_IR_diff"] == pytest.approx(4e-4)
        and same["pairs"] == 2
    )
    flipped = compare_tests(a, _summary({"p0": (0.2, 1), "p1": (0.1, 1)}, 0.15))
    assert not flipped["unchanged"] and flipped["rr_changed_pairs"] == ["p1"]
    assert flipped["means_differing"] == ["RR@0.05"]
    drift = compare_tests(a, _summary({"p0": (0.2, 1), "p1": (0.1, 0)}, 0.1506))
    assert (
        not drift["unchanged"]
        and drift["means_differing"] == ["IR"]
        and drift["rr_changed_pairs"] == []
    )


def test_portable_paths(monkeypatch, tmp_path):
    monkeypatch.setenv("MINCD_DATA", str(tmp_path / "data"))
    assert portable(
        {
            "a": [str(ROOT / "results" / "trunk" / "matr-cpu.pt")],
            "b": str(tmp_path / "data" / "x" / "y"),
            "c": "/elsewhere/run/best.ckpt",
            "d": "synthetic",
            "n": 3,
        }
    ) == {
        "a": ["results/trunk/matr-cpu.pt"],
        "b": "$MINCD_DATA/x/y",
        "c": "best.ckpt",
        "d": "synthetic",
        "n": 3,
    }


def _fake_committed(spec, model, training: dict) -> None:
    """Weights of ``model`` committed for ``spec`` as `commit-stage2` writes them (no training)."""
    path = weights_path(spec)
    sha = save_weights(path, model, "float16")
    path.with_suffix(".json").write_text(
        json.dumps(
            {
                "format": "mincd-bench-stage2/1",
                "weights": path.name,
                "sha256": sha,
                "dtype": "float16",
                "key": weight_key(spec),
                "training": training,
            }
        )
    )


def _training_info(spec) -> dict:
    return {
        "checkpoint": "best.ckpt",
        "train_s": 1.0,
        "prepare_s": 0.5,
        "init": "scratch",
        "init_sha256": None,
        "train_steps": 4,
        "epochs": 2,
        "train_pairs": 3,
        "val_pairs": 1,
        "train_scenes": list(spec.train),
        "train_data": {"name": "boxroom"},
        "selection": {"epoch": 1},
        "trainer": {},
    }


def test_fp16_weights_round_trip(tmp_path):
    cfg = load_config("smoke", ["stage2.enabled=true"])
    model = method_class("mincd")(cfg, neighbor_limits=[8, 8, 8, 8], train_scenes=("office",))
    save_weights(tmp_path / "w.pt", model, "float16")
    back = load_weights(tmp_path / "w.pt")
    assert type(back).__name__ == "MinCDMethod" and list(back.hparams.neighbor_limits) == [
        8,
        8,
        8,
        8,
    ]
    for (k, v), (k2, w) in zip(model.state_dict().items(), back.state_dict().items(), strict=False):
        assert k == k2 and w.dtype == v.dtype
        assert torch.equal(w, v.half().to(v.dtype) if v.is_floating_point() else v)
    with pytest.raises(InputError, match="expected stage-2 weights"):
        torch.save({"format": "other"}, tmp_path / "x.pt")
        load_weights(tmp_path / "x.pt")


def test_run_tests_matching_committed_weights_instead_of_training(
    tiny_prepared, results_dir, tmp_path, monkeypatch, capsys
):
    from mincd_bench.commands.run import run_spec

    monkeypatch.setenv("MINCD_STAGE2", str(tmp_path / "stage2"))
    spec = RunSpec(
        "matr",
        ("office",),
        ("office",),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("stage2.enabled=true",),
    )
    model = method_class("matr")(
        spec.config, neighbor_limits=[8, 8, 8, 8], train_scenes=("office",)
    )
    _fake_committed(spec, model, _training_info(spec))
    assert weights_path(spec) == tmp_path / "stage2" / "office" / "matr-seed0.pt"
    record = run_spec(spec, progress=False)
    out = capsys.readouterr().out
    assert (
        "using the committed stage-2 weights" in out
        and "instead of training (--retrain trains)" in out
    )
    assert record.data["weights"]["dtype"] == "float16" and record.counts.train_steps == 4
    assert record.checkpoint.endswith("office/matr-seed0.pt") and record.training_reused
    assert not (results_dir / "trainings" / spec.train_id).exists()  # nothing trained
    # another seed does not match: it trains (and says why the file does not stand for it)
    other = RunSpec(
        "matr",
        ("office",),
        ("office",),
        data=str(tiny_prepared),
        profile="smoke",
        seed=1,
        overrides=("stage2.enabled=true",),
    )
    assert find_committed(other) == (None, None)  # no file for seed 1 at all
    _fake_committed(other, model, _training_info(other))
    record_file = weights_path(other).with_suffix(".json")
    body = json.loads(record_file.read_text())
    body["key"]["config_digest"] = "0" * 16
    record_file.write_text(json.dumps(body))
    assert find_committed(other)[1].endswith(
        "office/matr-seed1.pt was trained with another config_digest"
    )
    # an edited file is an error, not silently other weights
    body["key"] = weight_key(other)
    record_file.write_text(json.dumps(body))
    weights_path(other).write_bytes(weights_path(other).read_bytes() + b"x")
    with pytest.raises(InputError, match="expected sha256"):
        find_committed(other)


@pytest.mark.slow
def test_retrain_trains_and_commit_writes_a_portable_record(
    tiny_prepared, results_dir, tmp_path, monkeypatch, capsys
):
    from mincd_bench.bench.running.stage2 import commit
    from mincd_bench.commands.run import run_spec

    monkeypatch.setenv("MINCD_STAGE2", str(tmp_path / "stage2"))
    spec = RunSpec(
        "matr",
        ("office",),
        ("office",),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("stage2.enabled=true",),
    )
    _fake_committed(
        spec, method_class("matr")(spec.config, neighbor_limits=[8, 8, 8, 8]), _training_info(spec)
    )
    trained = run_spec(spec, force=True, progress=False, retrain=True)
    assert (
        "weights" not in trained.data
        and trained.counts.train_steps == 4
        and trained.counts.epochs == 2
    )
    record = commit(spec, progress=False)
    text = weights_path(spec).with_suffix(".json").read_text()
    assert "/tmp" not in text and str(ROOT) not in text and str(tiny_prepared) not in text
    assert record["key"] == weight_key(spec) and record["training"]["train_steps"] == 4
    assert record["dtype"] == ("float16" if record["fp16_check"]["unchanged"] else "float32")
    assert record["fp16_check"]["pairs"] == trained.mean["pairs"] == record["test"]["pairs"]

    # fp32 asked: one test (fp32), no fp16 check, the same test summary
    from mincd_bench.bench.running import harness

    tested, real = [], harness.evaluate_on

    def counted(model, *a, **k):
        tested.append(model)
        return real(model, *a, **k)

    monkeypatch.setattr(harness, "evaluate_on", counted)
    forced = commit(spec, dtype="float32", progress=False)
    assert len(tested) == 1 and forced["fp16_check"] is None and forced["dtype"] == "float32"
    assert json.dumps(forced["test"], sort_keys=True) == json.dumps(record["test"], sort_keys=True)
    capsys.readouterr()
    again = run_spec(spec, force=True, progress=False)
    assert "using the committed stage-2 weights" in capsys.readouterr().out
    if record["fp16_check"]["unchanged"]:

        def printed(
            mean: dict,
        ) -> str:  # NaN (RRE/RTE of a test without a success) reads the same on both sides
            return json.dumps({k: round(v, 3) for k, v in mean.items()}, sort_keys=True)

        assert printed(again.mean) == printed(trained.mean)


# +BPnPNet's pose terms count only where its RANSAC-PnP solve is valid, which the 6-9 keypoints of a
# smoke pair never give; its Sinkhorn correspondence term is its own loss on every step
OWN_LOSSES = {
    "diffpnp": ("pose_loss",),
    "bpnp": ("bpnp_corr_loss",),
    "mincd": ("key_loss", "chamfer_loss"),
}


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(OWN_LOSSES))
def test_smoke_stage2_trains_each_variant_with_its_own_losses_non_zero(
    method, tiny_prepared, results_dir
):
    """Stage 2 from step 0: every logged step of the variant's own terms is finite and not 0 (a
    variant whose own loss stayed 0 would be MATR fine-tuned under another name). The cpu profile's
    trunk hands the PnP variants MATR's fine matches; a scratch smoke model matches nothing at the
    paper's fine threshold (0.5 (cos + 1) of random unit features is ~0.5 < 0.75), so the PnP
    variants take every fine candidate here (``fine_threshold=0``), as a trained matcher would give
    them."""
    import math

    from mincd_bench.bench.reporting.records import training_dir
    from mincd_bench.bench.running.execute import train_and_test
    from tests.methods.logs import logged_values

    matches = () if method == "mincd" else ("model.matching.fine_threshold=0.0",)
    spec = RunSpec(
        method,
        ("chess",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        seed=0,
        overrides=("stage2.enabled=true",) + matches,
    )
    rec = train_and_test(spec, training_dir(spec), progress=False)
    assert (rec.counts.train_steps, rec.counts.epochs) == (
        4,
        2,
    )  # smoke stage 2: 4 steps, 2 intervals
    for name in OWN_LOSSES[method]:
        values = logged_values(training_dir(spec), f"train/{name}_step")  # logged every 2nd step
        assert len(values) == 2 and [v != 0.0 and math.isfinite(v) for v in values] == [
            True,
            True,
        ], (name, values)
    if method == "mincd":
        assert rec.training_stats["mincd_losses_nonzero_share"] == 1.0  # every one of the 4 steps


def test_committed_weights_give_the_same_per_pair_rows_in_a_fresh_results_root_at_any_thread_count(
    tiny_prepared, results_dir, tmp_path, monkeypatch
):
    """What `compare` reads of a committed seed (its per-pair rows) is a function of the committed
    weights, the data and the torch build: a second test of the same weights, in another results
    root and at another torch thread count, gives the same rows and the same correspondences."""
    import numpy as np

    from mincd_bench.bench.reporting.compare import pair_rows
    from mincd_bench.bench.reporting.records import run_dir
    from mincd_bench.commands.run import run_spec

    monkeypatch.setenv("MINCD_STAGE2", str(tmp_path / "stage2"))
    # fine threshold 0: the random weights' fine matches all count, so RANSAC has work to do
    spec = RunSpec(
        "matr",
        ("office",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("stage2.enabled=true", "model.matching.fine_threshold=0.0"),
    )
    torch.manual_seed(0)
    model = method_class("matr")(
        spec.config, neighbor_limits=[8, 8, 8, 8], train_scenes=("office",)
    )
    _fake_committed(spec, model, _training_info(spec))
    threads = torch.get_num_threads()
    got = []
    try:
        for n, root in ((1, results_dir), (2, tmp_path / "other-results")):
            monkeypatch.setenv("MINCD_RESULTS", str(root))
            torch.set_num_threads(n)
            run_spec(spec, progress=False)
            folder = run_dir(spec)
            assert folder.is_relative_to(root)
            with np.load(folder / "correspondences.npz") as z:
                arrays = {k: z[k].copy() for k in z.files}
            got.append((pair_rows(folder), arrays))
    finally:
        torch.set_num_threads(threads)
    (rows, arrays), (rows2, arrays2) = got
    assert len(rows) == 4 and rows == rows2  # every test pair of both scenes (smoke: 2 a scene)
    # a pose was estimated (RANSAC, with its seeding, ran on correspondences): rows with content
    assert [r.rmse < float("inf") for r in rows] == [False, False, False, True]
    assert arrays.keys() == arrays2.keys()
    for k in arrays:
        np.testing.assert_array_equal(arrays[k], arrays2[k], err_msg=k)


def test_the_weight_key_of_a_paper_input_method_names_the_prepared_format():
    from mincd_bench.data.prepare import PREPARED_FORMAT

    matr = RunSpec("matr", ("office",), (), profile="smoke", overrides=("stage2.enabled=true",))
    mincd = RunSpec("mincd", ("office",), (), profile="smoke", overrides=("stage2.enabled=true",))
    assert "prepared_format" not in weight_key(matr)  # MATR reads no point normals
    assert weight_key(mincd)["prepared_format"] == PREPARED_FORMAT
    old = {**weight_key(mincd), "prepared_format": PREPARED_FORMAT - 1}
    assert key_mismatch(old, weight_key(mincd)) == ["prepared_format"]


COMMITTED_STAGE2 = {  # train scene -> the committed stage-2 weights (method-seed)
    "office": [
        f"{m}-seed{s}" for m in ("bpnp", "diffpnp", "matr", "matr_sn", "mincd") for s in (0, 1)
    ],
    "chess": [f"{m}-seed0" for m in ("bpnp", "diffpnp", "matr", "matr_sn", "mincd")],
    "kitchen": [f"{m}-seed0" for m in ("bpnp", "diffpnp", "matr", "matr_sn", "mincd")],
}


def test_the_committed_stage2_weights_stand_for_todays_cpu_runs(monkeypatch):
    """The repository's committed stage-2 weights still match the cpu profile's runs of their train
    scene: a change of the profile, the trunk or the stand-in that moves them must retrain and
    commit them again (or remove them), never leave weights that no run reuses."""
    monkeypatch.setenv("MINCD_STAGE2", str(ROOT / "results" / "stage2"))
    scenes = sorted(p.name for p in (ROOT / "results" / "stage2").iterdir() if p.is_dir())
    assert scenes == sorted(COMMITTED_STAGE2)
    for scene, expected in COMMITTED_STAGE2.items():
        committed = sorted(p.stem for p in (ROOT / "results" / "stage2" / scene).glob("*.pt"))
        assert committed == sorted(expected)
        for name in committed:
            method, seed = name.rsplit("-seed", 1)
            found, why = find_committed(
                RunSpec(method, (scene,), (), "synthetic", "cpu", int(seed))
            )
            assert why is None and found is not None and found.record["method"] == method
