import dataclasses
import json

import pytest

from mincd_bench.bench import records
from mincd_bench.bench.records import RunRecord, RunSpec, find_record, read_record, write_record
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
    from mincd_bench.data import registry

    profile = tmp_path / "mine.yaml"
    profile.write_text("base: smoke\ntrain: {epochs: 1}\n")
    spec = RunSpec("matr", ("chess",), ("fire",), profile=str(profile))
    before = (spec.run_id, spec.train_id)
    profile.write_text("base: smoke\ntrain: {epochs: 2}\n")  # an edited profile is another experiment
    edited = RunSpec("matr", ("chess",), ("fire",), profile=str(profile))  # a spec reads its profile once
    assert edited.run_id != before[0] and edited.train_id != before[1]

    synth, real = RunSpec("matr", ("chess",), ()), RunSpec("matr", ("chess",), (), data=str(tmp_path))
    ids = synth.run_id, synth.train_id, real.run_id
    monkeypatch.setitem(registry.SYNTHETIC, "synthetic-7scenes",
                        dataclasses.replace(registry.SYNTHETIC["synthetic-7scenes"], frames=600))
    assert synth.run_id != ids[0] and synth.train_id != ids[1]  # a new synthetic default is new data
    assert real.run_id == ids[2]


def test_record_round_trip_atomic(results_tmp):
    spec = RunSpec("oracle", (), ("chess",), overrides=("oracle.noise_px=1.0",))
    rec = RunRecord(spec=spec, metrics={"chess": {"IR": 0.5}}, mean={"IR": 0.5}, hardware={"cpu_count": 2})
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
    relative, absolute = RunSpec("matr", ("chess",), (), data="prepared"), RunSpec("matr", ("chess",), (), data=str(data))
    assert relative.data == absolute.data == str(data)
    assert relative.run_id == absolute.run_id and relative.train_id == absolute.train_id
    (data / "metadata" / "train.pkl").write_bytes(b"other pairs")  # prepared again: other pairs
    again = RunSpec("matr", ("chess",), (), data="./prepared")
    assert again.run_id != absolute.run_id and again.train_id != absolute.train_id
    assert RunSpec("matr", ("chess",), ()).data == "synthetic"
