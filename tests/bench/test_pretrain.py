"""`mincd-bench pretrain` on the smoke profile: exact resume, continuation from the trunk, the trunk
file."""

import json

import pytest
import torch

from mincd_bench.bench.running.pretrain import EpochSampler, StepDataset, next_lr, pretrain, spread
from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.methods.base import MatrMethod
from mincd_bench.models.trunk import load_trunk_into, read_trunk, sha256_file


def _weights(path):
    return read_trunk(path)["state_dict"]


def _run(data, out, steps):
    return pretrain("smoke", str(data), steps=steps, out=out, progress=False)


def _strip(curve):  # the wall-clock fields differ between runs
    return [{k: v for k, v in p.items() if k not in ("hours", "epoch_s")} for p in curve]


def test_resume_from_the_checkpoint_is_exact(tiny_prepared, results_dir, tmp_path):
    straight = _run(tiny_prepared, tmp_path / "a", 6)
    _run(
        tiny_prepared, tmp_path / "b", 2
    )  # stopped after the first epoch (smoke: 2 steps per epoch)
    resumed = _run(tiny_prepared, tmp_path / "b", 6)
    a, b = _weights(tmp_path / "a" / "matr-smoke.pt"), _weights(tmp_path / "b" / "matr-smoke.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert straight["steps"] == resumed["steps"] == 6 and straight["epochs"] == 3
    assert _strip(straight["curve"]) == _strip(resumed["curve"])
    assert [s["resumed_from"].split()[0] for s in resumed["sessions"]] == ["scratch", "checkpoint"]
    # each session of the record says what it trained on (a prepared folder: no synthetic spec)
    assert [(s["data_spec"], s["train_pairs"]) for s in resumed["sessions"]] == [
        (None, resumed["train_pairs"])
    ] * 2
    assert set(straight["curve"][-1]) >= {
        "val_IR",
        "val_PIR",
        "val_FMR",
        "val_RR@0.05",
        "train_loss",
        "train_fine_loss",
    }


def test_continues_from_the_trunk_without_a_checkpoint(tiny_prepared, results_dir, tmp_path):
    out = tmp_path / "c"
    first = _run(tiny_prepared, out, 4)
    (out / "last.ckpt").unlink()  # another machine: only the committed trunk and its record
    before = _weights(out / "matr-smoke.pt")
    more = _run(tiny_prepared, out, 6)
    assert more["steps"] == 6 and len(more["curve"]) == 3 and more["curve"][:2] == first["curve"]
    assert (
        more["sessions"][-1]["resumed_from"].startswith("trunk")
        and more["sessions"][-1]["start_epoch"] == 2
    )
    after = _weights(out / "matr-smoke.pt")
    assert any(not torch.equal(before[k], after[k]) for k in before)
    # asking for fewer steps than done trains nothing and returns the record
    assert _run(tiny_prepared, out, 4)["steps"] == 6


def test_a_continuation_from_the_trunk_takes_up_the_lr_where_the_curve_left_it(
    tiny_prepared, results_dir, tmp_path
):
    out = tmp_path / "g"
    cfg = load_config("smoke")
    lr0, gamma = float(cfg.train.lr), float(cfg.pretrain.lr_gamma)
    first = _run(tiny_prepared, out, 4)  # 2 epochs at the profile's gamma
    assert [p["lr"] for p in first["curve"]] == [lr0, lr0 * gamma]
    (
        out / "last.ckpt"
    ).unlink()  # continued from the trunk, with another gamma: one step of it past the last lr
    more = pretrain(
        "smoke",
        str(tiny_prepared),
        steps=8,
        out=out,
        progress=False,
        overrides=("pretrain.lr_gamma=0.5",),
    )
    assert [p["lr"] for p in more["curve"]] == [
        lr0,
        lr0 * gamma,
        lr0 * gamma * 0.5,
        lr0 * gamma * 0.5 * 0.5,
    ]


def test_pretrain_lr_restarts_a_new_run_from_the_trunk_and_leaves_a_resumed_checkpoint_alone(
    tiny_prepared, results_dir, tmp_path
):
    out = tmp_path / "w"
    lr0, gamma = float(load_config("smoke").train.lr), float(load_config("smoke").pretrain.lr_gamma)
    first = pretrain(
        "smoke",
        str(tiny_prepared),
        steps=4,
        out=out,
        progress=False,
        overrides=("pretrain.lr=3e-3",),
    )
    assert [p["lr"] for p in first["curve"]] == [3e-3, 3e-3 * gamma]  # from scratch, too
    assert first["sessions"][0]["resumed_from"] == "scratch, lr restarted at 0.003 (pretrain.lr)"
    (out / "last.ckpt").unlink()  # a new run from the trunk file: warm restart at 2e-3, gamma 0.5
    more = pretrain(
        "smoke",
        str(tiny_prepared),
        steps=6,
        out=out,
        progress=False,
        overrides=("pretrain.lr=2e-3", "pretrain.lr_gamma=0.5"),
    )
    assert [p["lr"] for p in more["curve"]] == [3e-3, 3e-3 * gamma, 2e-3]
    # stopped and resumed from last.ckpt with the same command: its schedule goes on, not a second
    # restart
    resumed = pretrain(
        "smoke",
        str(tiny_prepared),
        steps=8,
        out=out,
        progress=False,
        overrides=("pretrain.lr=2e-3", "pretrain.lr_gamma=0.5"),
    )
    assert [p["lr"] for p in resumed["curve"]] == [3e-3, 3e-3 * gamma, 2e-3, 1e-3]
    assert resumed["sessions"][-1]["resumed_from"].startswith("checkpoint")
    assert lr0 not in [p["lr"] for p in resumed["curve"]]
    for bad, expected in (
        ("pretrain.lr=0", "expected a number > 0.0, found 0.0"),
        ("pretrain.lr=-1e-4", "expected a number > 0.0, found -0.0001"),
        ("pretrain.lr=fast", 'expected a number or null (the profile has null), found "fast"'),
    ):
        with pytest.raises(InputError) as err:
            pretrain(
                "smoke",
                str(tiny_prepared),
                steps=2,
                out=tmp_path / "bad",
                progress=False,
                overrides=(bad,),
            )
        assert str(err.value) == f"--set {bad}: {expected}"


def test_next_lr_of_a_record_without_the_lr_in_its_curve_assumes_one_gamma():
    assert next_lr([{"step": 800}], 1e-4, 0.98, 2) == 1e-4 * 0.98**2
    assert next_lr([], 1e-4, 0.98, 0) == 1e-4
    assert next_lr([{"step": 800, "lr": 3e-5}], 1e-4, 0.5, 2) == 1.5e-5


def test_trunk_matches_its_record_and_loads_strictly(tiny_prepared, results_dir, tmp_path):
    record = _run(tiny_prepared, tmp_path / "d", 2)
    weights = tmp_path / "d" / record["weights"]
    assert sha256_file(weights) == record["sha256"]
    assert record["dtype"] == "float16" and all(
        v.dtype == torch.float16 for v in _weights(weights).values() if v.is_floating_point()
    )
    model = MatrMethod(load_config("smoke"))
    load_trunk_into(model, weights)
    got = model.model.state_dict()
    assert all(
        torch.equal(got[k].half(), v) for k, v in _weights(weights).items() if v.is_floating_point()
    )
    assert record["parameters"] == sum(p.numel() for p in model.model.parameters())
    assert (
        record["config_digest"]
        == json.loads((tmp_path / "d" / "matr-smoke.json").read_text())["config_digest"]
    )
    # another profile's MATR has other shapes: one clear error
    with pytest.raises(InputError, match="expected a trunk of this profile's MATR"):
        load_trunk_into(MatrMethod(load_config("cpu")), weights)


def test_bad_trunk_files_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="expected a trunk file"):
        read_trunk(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a trunk")
    with pytest.raises(InputError, match="expected a trunk written by"):
        read_trunk(bad)
    torch.save({"state_dict": {}}, bad)
    with pytest.raises(InputError, match="format"):
        read_trunk(bad)


def test_step_order_depends_only_on_the_sample_number():
    pairs = list(range(5))

    class Fake:  # stands in for PairDataset: returns (pair index, the first draw of its generator)
        def __len__(self):
            return len(pairs)

        def sample(self, index, rng):
            return index, float(rng.random())

    data = StepDataset(Fake(), seed=3)
    cycle0 = [data[g][0] for g in range(5)]
    assert sorted(cycle0) == pairs  # each cycle visits every pair once
    assert [data[g] for g in (7, 2, 7)] == [
        StepDataset(Fake(), 3)[7],
        StepDataset(Fake(), 3)[2],
        data[7],
    ]
    sampler = EpochSampler(4, offset_epochs=2)
    sampler.set_epoch(1)
    assert list(sampler) == [12, 13, 14, 15]


def test_spread_takes_evenly_spaced_pairs_per_scene():
    class P:
        def __init__(self, scene, i):
            self.scene, self.i = scene, i

    pairs = [P("a", i) for i in range(9)] + [P("b", i) for i in range(2)]
    assert [(p.scene, p.i) for p in spread(pairs, 3)] == [
        ("a", 0),
        ("a", 4),
        ("a", 8),
        ("b", 0),
        ("b", 1),
    ]


def test_eval_of_a_trunk_tests_matr_with_its_weights(tiny_prepared, results_dir, tmp_path):
    import hashlib

    from mincd_bench.bench.running.execute import evaluate_checkpoint
    from mincd_bench.models.trunk import is_trunk

    record = _run(tiny_prepared, tmp_path / "e", 2)
    weights = tmp_path / "e" / record["weights"]
    assert is_trunk(weights) and not is_trunk(tmp_path / "e" / "last.ckpt")
    rec = evaluate_checkpoint(weights, data=str(tiny_prepared), profile="smoke", progress=False)
    assert rec.spec.method == "matr" and rec.spec.profile == "smoke"
    assert rec.spec.checkpoint == hashlib.sha256(weights.read_bytes()).hexdigest()[:16]
    assert sorted(rec.metrics) == ["chess", "office"] and rec.metrics["chess"]["pairs"] == 2


def test_a_bad_data_path_is_an_error_even_with_nothing_left_to_train(tmp_path):
    import shutil

    from mincd_bench.models.trunk import record_path_of, trunk_path

    committed = trunk_path("cpu")  # a trunk past step 1: nothing left to train for --steps 1
    for f in (committed, record_path_of(committed)):
        shutil.copy(f, tmp_path / f.name)
    done = pretrain("cpu", None, steps=1, out=tmp_path, progress=False)
    assert done["sha256"] == sha256_file(tmp_path / committed.name)
    with pytest.raises(InputError, match="expected a prepared dataset folder or one of: synthetic"):
        pretrain("cpu", str(tmp_path / "nope"), steps=1, out=tmp_path, progress=False)


def test_an_epoch_checkpoint_logs_no_default_notice(tiny_prepared, results_dir, tmp_path):
    """The epoch checkpoint is a full one and says so: before, Lightning logged "`weights_only` was
    not set, defaulting to `False`" at every pretraining epoch."""
    import logging

    seen = []

    class Grab(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    logger = logging.getLogger("lightning.pytorch.trainer.connectors.checkpoint_connector")
    grab, level = Grab(), logger.level
    logger.addHandler(grab)
    logger.setLevel(logging.INFO)
    try:
        _run(tiny_prepared, tmp_path / "w", 4)
    finally:
        logger.removeHandler(grab)
        logger.setLevel(level)
    assert [m for m in seen if "weights_only" in m] == []
    assert "optimizer_states" in torch.load(
        tmp_path / "w" / "last.ckpt", map_location="cpu", weights_only=True
    )


def test_the_plan_counts_its_own_trunk_export_as_no_change_to_the_code(tmp_path, monkeypatch):
    """The record's git_commit (and each session's) leaves out the trunk files the export
    rewrites."""
    from mincd_bench.bench.reporting import records
    from mincd_bench.bench.running import pretrain as pt

    seen = []
    monkeypatch.setattr(
        records, "git_commit", lambda exclude=(): seen.append(tuple(exclude)) or "abc"
    )
    plan = pt.PretrainPlan("cpu", "synthetic-pretrain", 0, None, 1.0, (), tmp_path, "pretrain()")
    assert plan.trunk_file == tmp_path / "matr-cpu.pt" and plan.code_commit() == "abc"
    assert seen == [(tmp_path / "matr-cpu.pt", tmp_path / "matr-cpu.json")]
    default = pt.PretrainPlan(
        "cpu", "synthetic-pretrain", 0, None, 1.0, (), pt.work_dir("cpu"), "pretrain()"
    )
    assert default.trunk_file == pt.trunk_path("cpu")


def test_a_block_of_rooms_trains_only_on_it_and_validates_on_the_held_out_rooms(
    results_dir, tmp_path
):
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import load_pairs
    from tests.data.box_room import make_dataset

    raw = make_dataset(
        tmp_path / "raw", scenes=("office-r0", "office-r4", "office-r30"), frames=16, name="rooms"
    )
    data = tmp_path / "prepared"
    prepare_dataset(
        raw,
        data,
        PrepareOptions(
            fragment_frames=6, fragment_stride=3, voxel=0.02, val_every=0, overlap_threshold=0.3
        ),
    )
    block = pretrain(
        "smoke",
        str(data),
        steps=2,
        out=tmp_path / "b",
        progress=False,
        overrides=("pretrain.rooms=30-31",),
    )
    assert block["train_pairs"] == len(load_pairs(data, "train", ["office-r30"]))
    assert block["val_scenes"] == ["office-r4"]
    assert block["data"]["train_rooms"] == block["sessions"][-1]["train_rooms"] == "30-31"
    every = pretrain("smoke", str(data), steps=2, out=tmp_path / "e", progress=False)
    assert every["train_pairs"] == len(
        load_pairs(data, "train", ["office-r0", "office-r4", "office-r30"])
    )
    assert (
        every["val_scenes"] == ["office-r0", "office-r30", "office-r4"]
        and every["data"]["train_rooms"] is None
    )
    with pytest.raises(InputError, match="expected train pairs of rooms 40-41"):
        pretrain(
            "smoke",
            str(data),
            steps=2,
            out=tmp_path / "n",
            progress=False,
            overrides=("pretrain.rooms=40-41",),
        )
    with pytest.raises(InputError, match="pretrain.rooms"):
        pretrain(
            "smoke",
            str(data),
            steps=2,
            out=tmp_path / "x",
            progress=False,
            overrides=("pretrain.rooms=9-3",),
        )


def test_pretrain_takes_the_trainer_section_on_one_device(tiny_prepared, results_dir, tmp_path):
    """The run's trainer settings reach pretrain's Trainer (its loggers: a tensorboard folder);
    more than one device is refused before any work (the epoch sampler is not distributed)."""
    pytest.importorskip("tensorboard")
    out = tmp_path / "tb"
    pretrain(
        "smoke",
        str(tiny_prepared),
        steps=2,
        out=out,
        progress=False,
        overrides=("trainer.loggers=[csv,tensorboard]",),
    )
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["logs", "tensorboard"]
    with pytest.raises(InputError) as err:
        pretrain(
            "smoke",
            str(tiny_prepared),
            steps=2,
            out=tmp_path / "two",
            progress=False,
            overrides=("trainer.devices=2",),
        )
    assert str(err.value) == (
        "trainer.devices 2, num_nodes 1: expected one device for pretrain (its epoch sampler is "
        "not distributed)"
    )
