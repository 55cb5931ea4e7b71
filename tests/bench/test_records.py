import dataclasses
import json

import pytest

from mincd_bench.bench.reporting import records
from mincd_bench.bench.reporting.records import (
    RunRecord,
    RunSpec,
    find_record,
    read_record,
    write_record,
)
from mincd_bench.errors import InputError


@pytest.fixture(autouse=True)
def results_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path))
    return tmp_path


def test_run_id_is_order_independent_and_sensitive():
    a = RunSpec("matr", ("office", "chess"), ("fire",), seed=1)
    b = RunSpec("matr", ("chess", "office"), ("fire",), seed=1)
    assert a.run_id == b.run_id
    assert a.run_id != RunSpec("matr", ("chess", "office"), ("fire",), seed=2).run_id
    assert a.run_id != RunSpec("mincd", ("chess", "office"), ("fire",), seed=1).run_id
    assert a.run_id.startswith("matr-chess+office-cpu-s1-")


def test_ids_follow_the_profile_content_and_the_synthetic_spec(tmp_path, monkeypatch):
    from mincd_bench.data import standins

    profile = tmp_path / "mine.yaml"
    profile.write_text("base: smoke\ntrain: {epochs: 1}\n")
    spec = RunSpec("matr", ("chess",), ("fire",), profile=str(profile))
    before = (spec.run_id, spec.train_id)
    profile.write_text(
        "base: smoke\ntrain: {epochs: 2}\n"
    )  # an edited profile is another experiment
    edited = RunSpec(
        "matr", ("chess",), ("fire",), profile=str(profile)
    )  # a spec reads its profile once
    assert edited.run_id != before[0] and edited.train_id != before[1]

    synth, real = (
        RunSpec("matr", ("chess",), ()),
        RunSpec("matr", ("chess",), (), data=str(tmp_path)),
    )
    ids = synth.run_id, synth.train_id, real.run_id
    monkeypatch.setitem(
        standins.SYNTHETIC,
        "synthetic-7scenes",
        dataclasses.replace(standins.SYNTHETIC["synthetic-7scenes"], frames=600),
    )
    assert (
        synth.run_id != ids[0] and synth.train_id != ids[1]
    )  # a new synthetic default is new data
    assert real.run_id == ids[2]


def test_record_round_trip_atomic(results_tmp):
    spec = RunSpec("oracle", (), ("chess",), overrides=("oracle.noise_px=1.0",))
    rec = RunRecord(
        spec=spec, metrics={"chess": {"IR": 0.5}}, mean={"IR": 0.5}, hardware={"cpu_count": 2}
    )
    path = write_record(rec)
    assert path == results_tmp / "runs" / spec.run_id / "record.json"
    assert not list(path.parent.glob("*.tmp"))
    back = find_record(spec)
    assert back.spec == spec and back.metrics == rec.metrics
    assert json.loads(path.read_text())["run_id"] == spec.run_id
    assert find_record(RunSpec("oracle", (), ("fire",))) is None


def test_corrupt_record_names_the_file(results_tmp):
    bad = results_tmp / "runs" / "x" / "record.json"
    bad.parent.mkdir(parents=True)
    bad.write_text("{not json")
    with pytest.raises(InputError, match="record.json"):
        read_record(bad)
    with pytest.raises(InputError):
        records.all_records()


def test_ids_include_the_trunk_a_learned_method_starts_from(tmp_path):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(b"trunk a")
    b.write_bytes(b"trunk b")

    def spec(method, init):
        return RunSpec(method, ("office",), (), profile="smoke", overrides=(f"train.init={init}",))

    import hashlib

    assert spec("matr", a)._identity()["init_sha256"] == hashlib.sha256(b"trunk a").hexdigest()
    assert spec("matr", a).run_id != spec("matr", b).run_id
    assert spec("matr", a).train_id != spec("matr", b).train_id
    assert "init_sha256" not in spec("matr", "scratch")._identity()
    assert "init_sha256" not in spec("oracle", a)._identity()  # the oracle trains nothing
    b.write_bytes(b"trunk a")  # the same bytes under another name: the same weights
    assert spec("matr", b)._identity()["init_sha256"] == spec("matr", a)._identity()["init_sha256"]


def test_a_dataset_path_is_keyed_on_its_resolved_path_and_metadata(tmp_path, monkeypatch):
    data = tmp_path / "prepared"
    (data / "metadata").mkdir(parents=True)
    (data / "metadata" / "train.pkl").write_bytes(b"pairs v1")
    monkeypatch.chdir(tmp_path)
    relative, absolute = (
        RunSpec("matr", ("chess",), (), data="prepared"),
        RunSpec("matr", ("chess",), (), data=str(data)),
    )
    assert relative.data == absolute.data == str(data)
    assert relative.run_id == absolute.run_id and relative.train_id == absolute.train_id
    (data / "metadata" / "train.pkl").write_bytes(b"other pairs")  # prepared again: other pairs
    again = RunSpec("matr", ("chess",), (), data="./prepared")
    assert again.run_id != absolute.run_id and again.train_id != absolute.train_id
    assert RunSpec("matr", ("chess",), ()).data == "synthetic"


PINNED_PROFILE = """\
data: {image_size: [480, 640]}
train: {init: scratch, epochs: 3, lr: 0.0001}
oracle: {noise_px: 0.0, outliers: 0.0}
trainer: {accelerator: auto, devices: auto, num_nodes: 1, strategy: auto, precision: "32", \
loggers: [csv]}
"""


def test_run_ids_of_fixed_specs_are_pinned(tmp_path, monkeypatch):
    """The identity computation, pinned on a self-contained profile (no built-in profile, no
    synthetic spec, no trunk): ids computed before issue 14's redesign (at 6bf7e08). The profile
    states the image size (pixel quantities are scaled from it; 640 wide leaves them as stated)."""
    from mincd_bench import config

    (tmp_path / "pinned.yaml").write_text(PINNED_PROFILE)
    monkeypatch.setattr(config, "PROFILE_DIR", tmp_path)
    trained = RunSpec(
        "matr",
        ("b", "a"),
        ("c",),
        "/nonexistent/pinned-data",
        "pinned",
        2,
        overrides=("train.epochs=5", 'trainer.precision="bf16-mixed"'),
    )
    oracle = RunSpec(
        "oracle",
        (),
        (),
        "/nonexistent/pinned-data",
        "pinned",
        0,
        overrides=("oracle.outliers=0.5",),
        checkpoint="0123456789abcdef",
    )
    assert (trained.run_id, trained.train_id, trained._config_digest) == (
        "matr-a+b-pinned-s2-25a50174affb",
        "matr-a+b-pinned-s2-22830ca8cf10",
        "c72cca11d5518e8f",
    )
    assert (oracle.run_id, oracle.train_id, oracle._config_digest) == (
        "oracle-none-pinned-s0-ad7fde31021a",
        "oracle-all-pinned-s0-4582ff823f83",
        "81e295126506abbe",
    )


def test_run_ids_on_the_built_in_profiles_are_pinned():
    """Ids of table runs on the built-in profiles. They move when a profile, the synthetic spec (its
    version included), the committed trunk (its sha256 is part of a cpu id) or, for a model that
    reads point colours and normals, the prepared format changes: then say so in CHANGELOG.md and
    pin the new ids; never with a refactoring of the code that computes them."""
    specs = [
        RunSpec("matr", ("office",), (), "synthetic", "cpu", 0),
        RunSpec(
            "oracle", (), ("chess",), "synthetic", "smoke", 0, overrides=("oracle.noise_px=1.0",)
        ),
        RunSpec(
            "mincd",
            ("kitchen",),
            (),
            "synthetic",
            "smoke",
            1,
            test_data="synthetic-scannet-like",
            overrides=("trainer.devices=2",),
        ),
    ]
    assert [(s.run_id, s.train_id) for s in specs] == [
        (
            "matr-office-cpu-s0-ab93b0656051",
            "matr-office-cpu-s0-fd0775a52501",
        ),  # cpu: tau 21 px^2, stage 2 on
        ("oracle-none-smoke-s0-98bfb7d6304f", "oracle-all-smoke-s0-0554d3fb3ad5"),
        ("mincd-kitchen-smoke-s1-c5843e03bbfd", "mincd-kitchen-smoke-s1-293acebca56b"),
    ]  # prepared format 3
    # MATR's inputs read no point normals: the prepared format is not part of its id
    assert (
        "prepared_format" not in specs[0]._identity()
        and specs[2]._identity()["prepared_format"] == 3
    )


def test_a_schema_1_record_loads_with_its_timings_split(results_tmp):
    """Records written before the timings were split (``results/runs/*/record.json`` on disk) still
    load: seconds, counts and the 0/1 reuse flag of the one ``timings`` dict go to their fields."""
    spec = RunSpec("matr", ("office",), (), profile="smoke")
    body = {
        "spec": {
            "method": "matr",
            "train": ["office"],
            "test": [],
            "data": "synthetic",
            "profile": "smoke",
            "seed": 0,
            "overrides": [],
            "test_data": "",
            "checkpoint": "",
        },
        "metrics": {"office": {"IR": 0.5}},
        "mean": {"IR": 0.5},
        "config": {},
        "data": {"name": "synthetic"},
        "timings": {
            "epochs": 8.0,
            "prepare_s": 0.98,
            "test_pairs": 107.0,
            "test_s": 30.1,
            "train_pairs": 30.0,
            "train_s": 133.5,
            "train_steps": 240.0,
            "training_reused": 1.0,
            "val_pairs": 4.0,
        },
        "checkpoint": "/x/best.ckpt",
        "selection": {},
        "trainer": {},
        "git_commit": "abc",
        "hardware": {},
        "created": "2026-12-16T00:00:00+00:00",
        "schema": 1,
        "run_id": spec.run_id,
    }
    path = results_tmp / "runs" / spec.run_id / "record.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(body))
    old = find_record(spec)
    assert old.timings == records.Timings(test_s=30.1, prepare_s=0.98, train_s=133.5)
    assert old.counts == records.Counts(
        test_pairs=107, train_steps=240, epochs=8, train_pairs=30, val_pairs=4
    )
    assert old.training_reused is True and old.schema == records.SCHEMA == 2
    oracle = dict(body, timings={"test_s": 2.5}, checkpoint=None)  # an oracle's: seconds only
    assert RunRecord.from_dict(oracle).timings == records.Timings(test_s=2.5)
    assert (
        RunRecord.from_dict(oracle).counts == records.Counts()
        and not RunRecord.from_dict(oracle).training_reused
    )
    # written again, it is this schema's layout, and reads back the same
    write_record(old)
    again = json.loads(path.read_text())
    assert again["timings"] == {"test_s": 30.1, "prepare_s": 0.98, "train_s": 133.5}
    assert again["counts"] == {
        "test_pairs": 107,
        "train_steps": 240,
        "epochs": 8,
        "train_pairs": 30,
        "val_pairs": 4,
    }
    assert again["training_reused"] is True and again["schema"] == 2
    assert read_record(path) == old


def test_the_trunk_record_and_the_run_ids_share_one_config_digest():
    from mincd_bench.config import load_config

    cfg = load_config("smoke")
    spec = RunSpec("matr", ("chess",), (), profile="smoke")
    assert records.config_digest(cfg) == spec._config_digest
    assert spec.config == cfg and spec.config is spec.config  # resolved once per spec


def test_git_commit_is_dirty_for_changed_tracked_files_except_the_excluded(tmp_path, monkeypatch):
    """A trunk's record must not read "+dirty" because its training exported an epoch: the export
    rewrites the tracked trunk file, which git_commit is not to count as a change to the code."""
    import subprocess

    def git(*args):
        subprocess.run(
            ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
            cwd=tmp_path,
            check=True,
            capture_output=True,
        )

    git("init", "-q")
    (tmp_path / "code.py").write_text("a = 1\n")
    (tmp_path / "trunk.pt").write_bytes(b"w0")
    git("add", ".")
    git("commit", "-qm", "c")
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True
    ).stdout.strip()
    monkeypatch.setattr(records, "ROOT", tmp_path)
    (tmp_path / "untracked.txt").write_text("x")
    assert records.git_commit() == head  # untracked files do not count
    (tmp_path / "trunk.pt").write_bytes(b"w1")
    assert records.git_commit() == head + "+dirty"
    assert (
        records.git_commit(
            exclude=(tmp_path / "trunk.pt", tmp_path / "missing.json", "/elsewhere/x.pt")
        )
        == head
    )
    (tmp_path / "code.py").write_text("a = 2\n")
    assert records.git_commit(exclude=(tmp_path / "trunk.pt",)) == head + "+dirty"


@pytest.mark.parametrize(
    "content, found",
    [
        (b"\xff\xfe{", "'utf-8' codec can't decode byte 0xff in position 0: invalid start byte"),
        (b'{"spec": 5}', "'int' object has no attribute 'items'"),
    ],
)
def test_a_record_that_is_not_utf8_or_has_a_bad_spec_is_one_error(tmp_path, content, found):
    from mincd_bench.bench.reporting.records import SCHEMA, read_record

    path = tmp_path / "record.json"
    path.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_record(path)
    assert str(err.value) == f"{path}: expected a run record (JSON, schema {SCHEMA}): {found}"
