"""benchmarks/trunk_gap.py on a smoke trunk: its held-out rows are the pretraining's own validation,
its train rows the training rooms' pairs without augmentation."""

from __future__ import annotations

import lightning as L
import pytest

from mincd_bench.errors import InputError
from tests.scripts import load_script


def _gap():
    return load_script("benchmarks/trunk_gap.py", "trunk_gap_bench")


def test_held_out_rows_equal_the_pretraining_validation_of_the_same_trunk(
    tiny_prepared, results_dir, tmp_path
):
    from mincd_bench.bench.reporting.measurements import bench_meta
    from mincd_bench.bench.running.pretrain import PretrainDataModule, pretrain
    from mincd_bench.config import load_config
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.models.trunk import load_trunk_into, read_trunk

    record = pretrain("smoke", str(tiny_prepared), steps=2, out=tmp_path, progress=False)
    trunk = tmp_path / record["weights"]
    gap = _gap()
    # a 2-step trunk has no patch pair at the protocol's overlap 0.3 (PIR 0): at overlap 0 its PIR
    # is 0.0625 on the held-out pairs, 0.167 on the train pairs (IR stays 0), values worth comparing
    loose = ("eval.ir_threshold=0.5", "eval.pir_acceptance_overlap=0.0")
    rows = gap.measure([trunk], "smoke", str(tiny_prepared), per_room=1, overrides=loose)
    two = gap.measure([trunk], "smoke", str(tiny_prepared), per_room=2, overrides=loose)[0]
    row = rows[0]
    assert (row["steps"], row["sha256"]) == (2, record["sha256"][:12])
    assert (row["train rooms"]["rooms"], row["train rooms"]["pairs"]) == (
        2,
        2,
    )  # chess and office, 1 pair each
    assert (two["train rooms"]["rooms"], two["train rooms"]["pairs"]) == (2, 4)
    assert (
        row["held-out rooms"]["pairs"] == record["val_pairs"] == 2
    )  # smoke validates 1 pair of each room
    every = gap.measure(
        [trunk],
        "smoke",
        str(tiny_prepared),
        per_room=1,
        overrides=loose + ("pretrain.val_pairs_per_room=1000",),
    )[0]
    assert (
        every["held-out rooms"]["pairs"] == record["data"]["pairs"]["test"] > 2
    )  # every pair of the held-out rooms
    assert row["held-out rooms"]["PIR"] > 0 and row["train rooms"]["PIR"] > 0
    # train groups by scene name: the same pairs, one set per group; the all-rooms mean is theirs
    split = gap.measure(
        [trunk],
        "smoke",
        str(tiny_prepared),
        per_room=1,
        overrides=loose,
        groups={"c": "^chess$", "o": "^office$"},
    )[0]
    assert split["sets"] == ["train rooms c", "train rooms o", "held-out rooms"]
    assert [(split[n]["rooms"], split[n]["pairs"]) for n in split["sets"][:2]] == [(1, 1), (1, 1)]
    assert (split["train rooms c"]["PIR"] + split["train rooms o"]["PIR"]) / 2 == pytest.approx(
        row["train rooms"]["PIR"], abs=1e-7
    )
    assert split["held-out rooms"] == row["held-out rooms"]
    with pytest.raises(
        InputError,
        match=r"--train-group: expected training rooms matching 'x' \(-r9\$\), found none",
    ):
        gap.measure([trunk], "smoke", str(tiny_prepared), per_room=1, groups={"x": "-r9$"})

    cfg = load_config("smoke", list(loose))
    cfg.train.init = "scratch"
    dm = PretrainDataModule(cfg, str(tiny_prepared))
    method = MatrMethod(cfg, neighbor_limits=read_trunk(trunk)["neighbor_limits"])
    load_trunk_into(method, trunk)
    dm.set_sample_transform(method.sample_transform())
    trainer = L.Trainer(
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    trainer.validate(method, datamodule=dm, verbose=False)
    for key in ("IR", "PIR", "FMR"):
        assert row["held-out rooms"][key] == pytest.approx(
            float(trainer.callback_metrics[f"val/{key}"]), abs=1e-7
        )
    md = gap.markdown(rows, bench_meta())
    assert f"| 2 | {record['sha256'][:12]} | held-out rooms | " in md


def test_train_group_values_are_parsed_or_refused_in_one_line(monkeypatch, capsys):
    gap = _gap()
    assert gap.parse_groups(["a=-r[0-3]$", "b=x=y"]) == {"a": "-r[0-3]$", "b": "x=y"}
    with pytest.raises(InputError, match=r"^--train-group: expected NAME=REGEX, found 'bad'$"):
        gap.parse_groups(["bad"])
    with pytest.raises(
        InputError, match=r"^--train-group: expected a regular expression after a=, found '\(' "
    ):
        gap.parse_groups(["a=("])
    # through main: one error line, nothing loaded or written
    monkeypatch.setattr("sys.argv", ["trunk_gap.py", "--train-group", "=x"])
    with pytest.raises(SystemExit) as exit_info:
        gap.main()
    assert exit_info.value.code == "error: --train-group: expected NAME=REGEX, found '=x'"
