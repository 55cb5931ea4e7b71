"""No silent wrong results: a diverged training, NaN weights, a half-prepared dataset, a trunk whose
bytes differ from its record, a corrupt trained.json or pretraining checkpoint: each one `error:`
line and a non-zero exit, no record written; and every path under one results root."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import torch

from mincd_bench.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _run_args(data, *extra):
    return [
        "run",
        "--method",
        "matr",
        "--train",
        "chess",
        "--test",
        "chess",
        "--data",
        str(data),
        "--profile",
        "smoke",
        "--set",
        "train.epochs=1",
        "--set",
        "train.max_steps_per_epoch=2",
        *extra,
    ]


def _lines(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


# ----------------------------------------------------------------------------- training diverges
@pytest.mark.parametrize("what", ["loss", "weights"])
def test_a_training_that_diverges_stops_with_one_line_and_writes_no_record(
    tiny_prepared, results_dir, monkeypatch, capsys, what
):
    from mincd_bench.methods.base import MatrMethod

    step, update, calls = MatrMethod.training_step, MatrMethod.optimizer_step, []

    def nan_loss_in_step_2(self, batch, batch_idx):
        out = step(self, batch, batch_idx)
        if self.global_step == 1:
            return (
                out * float("nan")
                if isinstance(out, torch.Tensor)
                else {**out, "loss": out["loss"] * float("nan")}
            )
        return out

    def inf_weights_after_update_2(self, *args, **kwargs):
        update(self, *args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            with torch.no_grad():
                next(self.parameters()).fill_(float("inf"))

    if what == "loss":
        monkeypatch.setattr(MatrMethod, "training_step", nan_loss_in_step_2)
    else:
        monkeypatch.setattr(MatrMethod, "optimizer_step", inf_weights_after_update_2)
    assert main(_run_args(tiny_prepared)) == 2
    err = _lines(capsys)
    train_dir = next(results_dir.glob("trainings/matr-*"))
    assert len(err) == 1 and err[0].startswith(f"error: training {train_dir}: ")
    if what == "loss":
        assert err[0] == (
            f"error: training {train_dir}: expected a finite loss, found nan in step 2 "
            "(no record written; try a lower train.lr)"
        )
    else:
        assert err[0].endswith("after step 2 (no record written; try a lower train.lr)")
        assert ": expected finite weights, found NaN or infinite values in model." in err[0]
    assert (
        not list(results_dir.glob("runs/*/record.json"))
        and not (train_dir / "trained.json").exists()
    )


def test_finite_training_names_the_first_non_finite_parameter():
    from mincd_bench.bench.running.harness import FiniteTraining, TrainingDiverged

    class Trainer:
        global_step = 7

    module = torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Linear(2, 1))
    check = FiniteTraining("training here")
    check.on_train_batch_end(Trainer(), module, {"loss": torch.tensor(1.0)}, None, 0)
    with torch.no_grad():
        module[1].bias.fill_(float("nan"))
    with pytest.raises(TrainingDiverged) as err:
        check.on_train_batch_end(Trainer(), module, {"loss": torch.tensor(1.0)}, None, 0)
    assert str(err.value) == (
        "training here: expected finite weights, found NaN or infinite values in 1.bias after "
        "step 7 (no record written; try a lower train.lr)"
    )
    with pytest.raises(TrainingDiverged, match="expected a finite loss, found inf in step 7"):
        check.on_train_batch_end(Trainer(), module, torch.tensor(float("inf")), None, 0)


# ----------------------------------------------------------------------------- NaN weights
def test_a_checkpoint_with_nan_weights_is_refused_before_the_test(tmp_path, results_dir, capsys):
    from mincd_bench.bench.running.execute import check_finite
    from mincd_bench.config import load_config
    from mincd_bench.errors import InputError
    from mincd_bench.methods.base import MatrMethod

    model = MatrMethod(load_config("smoke", ["train.init=scratch"]))
    check_finite(model, "here")
    name, tensor = next((n, t) for n, t in model.state_dict().items() if t.is_floating_point())
    with torch.no_grad():
        tensor.view(-1)[:3] = float("nan")
    with pytest.raises(InputError) as err:
        check_finite(model, "--checkpoint x.ckpt")
    assert str(err.value) == (
        f"--checkpoint x.ckpt: expected finite weights, found 3 of {tensor.numel()} values of "
        f"{name} NaN or infinite"
    )


# ----------------------------------------------------------------------------- half-prepared data
def _half_prepared(tiny_prepared, tmp_path) -> Path:
    folder = tmp_path / "half"
    shutil.copytree(tiny_prepared, folder)
    summary = json.loads((folder / "summary.json").read_text())
    (folder / "summary.json").write_text(json.dumps({**summary, "complete": False}))
    return folder


def test_data_check_and_run_refuse_a_half_prepared_folder_naming_its_source(
    tiny_prepared, tmp_path, results_dir, capsys
):
    folder = _half_prepared(tiny_prepared, tmp_path)
    source = json.loads((folder / "summary.json").read_text())["provenance"]["source"]
    pairs = sum(json.loads((folder / "summary.json").read_text())["pairs"].values())
    line = (
        f"error: {folder}: expected a completely prepared dataset, found one `data prepare` did "
        f"not finish ({pairs} pairs so far); rerun `mincd-bench data prepare {source} --out "
        f"{folder}` with the same options to finish"
    )
    assert main(["data", "check", str(folder)]) == 2
    assert _lines(capsys) == [line]
    assert main(_run_args(folder)) == 2
    assert _lines(capsys) == [line]
    assert not (results_dir / "trainings").exists() or not list(
        (results_dir / "trainings").glob("matr-*")
    )


def test_a_prepare_killed_before_its_metadata_is_named_as_such(
    tiny_prepared, tmp_path, results_dir, capsys
):
    folder = tmp_path / "killed"
    folder.mkdir()
    shutil.copy(tiny_prepared / "prepare.json", folder / "prepare.json")
    source = json.loads((folder / "prepare.json").read_text())["source"]
    assert main(_run_args(folder)) == 2
    assert _lines(capsys) == [
        f"error: {folder}: expected a completely prepared dataset, found one `data prepare` did "
        f"not finish (no metadata yet); rerun `mincd-bench data prepare {source} --out {folder}` "
        "with the same options to finish"
    ]


def test_a_complete_folder_and_a_stand_in_prepared_in_part_pass(tiny_prepared, tmp_path):
    from mincd_bench.data.prepared import unfinished

    assert unfinished(tiny_prepared) is None
    folder = _half_prepared(tiny_prepared, tmp_path)
    summary = json.loads((folder / "summary.json").read_text())
    (folder / "summary.json").write_text(
        json.dumps({**summary, "sequences_prepared": 1, "sequences": 4})
    )
    assert unfinished(folder) is None


# ----------------------------------------------------------------------------- trunk provenance
def _trunk(tmp_path) -> tuple[Path, Path]:
    from mincd_bench.config import load_config
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.models.trunk import save_trunk

    weights = tmp_path / "matr-smoke.pt"
    sha = save_trunk(
        weights, MatrMethod(load_config("smoke", ["train.init=scratch"])), {"profile": "smoke"}
    )
    record = weights.with_suffix(".json")
    record.write_text(json.dumps({"sha256": sha}))
    return weights, record


def test_a_trunk_whose_bytes_differ_from_its_record_is_one_line_unless_no_verify(
    tmp_path, results_dir, monkeypatch, capsys
):
    from mincd_bench.models.trunk import read_trunk

    monkeypatch.setenv("MINCD_NO_VERIFY", "")  # what --no-verify sets is undone after the test
    weights, record = _trunk(tmp_path)
    read_trunk(weights)  # matches its record
    record.write_text(json.dumps({"sha256": "0" * 64}))
    found = __import__("hashlib").sha256(weights.read_bytes()).hexdigest()
    line = (
        f"error: {weights}: expected the sha256 its record matr-smoke.json holds "
        f"(000000000000...), found {found[:12]}... (a changed or damaged file; --no-verify uses it "
        f"anyway)"
    )
    assert (
        main(
            [
                "eval",
                "--checkpoint",
                str(weights),
                "--profile",
                "smoke",
                "--data",
                str(tmp_path / "none"),
            ]
        )
        == 2
    )
    assert _lines(capsys) == [line]
    assert (
        main(
            [
                "run",
                "--method",
                "matr",
                "--train",
                "chess",
                "--data",
                str(tmp_path / "none"),
                "--profile",
                "smoke",
                "--set",
                f"train.init={weights}",
            ]
        )
        == 2
    )
    err = _lines(capsys)
    assert (
        err == [line] or "expected a prepared dataset folder" in err[0]
    )  # the data may be checked first
    assert (
        main(
            [
                "eval",
                "--checkpoint",
                str(weights),
                "--profile",
                "smoke",
                "--data",
                str(tmp_path / "none"),
                "--no-verify",
            ]
        )
        == 2
    )
    assert _lines(capsys) == [
        f"error: {tmp_path / 'none'}: expected a prepared dataset folder or one of: "
        + ", ".join(
            [
                "synthetic",
                *__import__("mincd_bench.data.registry", fromlist=["SYNTHETIC"]).SYNTHETIC,
            ]
        )
    ]
    record.write_text("{not json")
    os.environ["MINCD_NO_VERIFY"] = ""
    with pytest.raises(
        Exception, match="expected a trunk record: a JSON object with the trunk's sha256"
    ):
        read_trunk(weights)


@pytest.mark.parametrize(
    "blob, missing",
    [
        ({"format": "mincd-bench-trunk/1"}, "state_dict"),
        ({"format": "mincd-bench-trunk/1", "state_dict": {}}, "neighbor_limits"),
        ([1, 2], "format"),
    ],
)
def test_a_trunk_without_its_parts_is_one_line(tmp_path, blob, missing):
    from mincd_bench.errors import InputError
    from mincd_bench.models.trunk import read_trunk

    path = tmp_path / "t.pt"
    torch.save(blob, path)
    with pytest.raises(InputError) as err:
        read_trunk(path)
    expected = (
        "expected a trunk file of format mincd-bench-trunk/1"
        if missing == "format"
        else "expected a trunk with its state_dict (a mapping of tensors) and neighbor_limits (a "
        "list), as `mincd-bench pretrain` writes"
    )
    assert str(err.value) == f"{path}: {expected}"


# ----------------------------------------------------------------------------- one results root
def test_an_empty_results_variable_is_unset_and_a_relative_one_is_resolved_once(
    tmp_path, monkeypatch
):
    from mincd_bench.bench.reporting.records import RESULTS, from_root, results_dir, root_relative

    monkeypatch.setenv("MINCD_RESULTS", "")
    assert results_dir() == RESULTS
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINCD_RESULTS", "rel-results-h38")
    assert results_dir() == tmp_path / "rel-results-h38"
    monkeypatch.chdir(ROOT)
    assert results_dir() == tmp_path / "rel-results-h38"  # not the new working directory's
    ckpt = tmp_path / "rel-results-h38" / "trainings" / "t" / "checkpoints" / "best.ckpt"
    assert (
        root_relative(ckpt) == "trainings/t/checkpoints/best.ckpt"
        and from_root(root_relative(ckpt)) == ckpt
    )
    assert root_relative("/elsewhere/x.ckpt") == "/elsewhere/x.ckpt"


def test_trained_json_stores_its_checkpoint_relative_to_the_root_and_a_corrupt_one_is_one_line(
    results_dir,
):
    from mincd_bench.bench.running.harness import TrainedInfo
    from mincd_bench.errors import InputError

    ckpt = results_dir / "trainings" / "t" / "checkpoints" / "best.ckpt"
    info = TrainedInfo(str(ckpt), 1.0, 0.5, "scratch", None, 3, 1, 2, 0, ["chess"], {}, {}, {})
    path = results_dir / "trainings" / "t" / "trained.json"
    path.parent.mkdir(parents=True)
    info.write(path)
    assert json.loads(path.read_text())["checkpoint"] == "trainings/t/checkpoints/best.ckpt"
    assert TrainedInfo.read(path) == info
    for text in (b"\xff\xfe", b'"ab"', b"{", b'{"checkpoint": 5}'):
        path.write_bytes(text)
        with pytest.raises(InputError) as err:
            TrainedInfo.read(path)
        assert str(err.value).startswith(f"{path}: expected the record of a finished training")


def test_pretrain_exports_under_the_results_root_and_refuses_a_truncated_checkpoint(
    results_dir, tmp_path, monkeypatch
):
    from mincd_bench.bench.running import pretrain as pt
    from mincd_bench.errors import InputError

    plan = pt.PretrainPlan(
        "cpu", "synthetic-pretrain", 0, None, 1.0, (), pt.work_dir("cpu"), "pretrain()"
    )
    assert plan.trunk_file == results_dir / "trunk" / "matr-cpu.pt"
    out = tmp_path / "work"
    out.mkdir()
    (out / "last.ckpt").write_bytes(b"PK\x03\x04 half a zip")
    with pytest.raises(InputError) as err:
        pt.pretrain("smoke", None, 1, None, 0, (), out, progress=False)
    assert str(err.value).startswith(
        f"{out / 'last.ckpt'}: expected a pretraining checkpoint torch can read ("
    )
    (out / "last.ckpt").unlink()
    (out / "matr-smoke.pt").write_bytes(b"x")
    (out / "matr-smoke.json").write_text("{corrupt")
    monkeypatch.chdir(tmp_path)  # a relative --out is the cwd's folder, not the checkout's
    with pytest.raises(InputError) as err:
        pt.pretrain("smoke", None, 1, None, 0, (), Path("work"), progress=False)
    assert str(err.value) == (
        f"{out / 'matr-smoke.json'}: expected the trunk's record (JSON), could not read it "
        "(JSONDecodeError); restore it or pass --fresh"
    )


def test_the_committed_trunk_record_names_no_machine_path():
    def strings(node):
        if isinstance(node, dict):
            for v in node.values():
                yield from strings(v)
        elif isinstance(node, list):
            for v in node:
                yield from strings(v)
        elif isinstance(node, str):
            yield node

    record = json.loads((ROOT / "results" / "trunk" / "matr-cpu.json").read_text())
    assert [s for s in strings(record) if "/work/" in s or s.startswith("/")] == []
    assert record["data"]["root"] == "synthetic-pretrain-prepared"
