"""bench/running/execute.py: the one execute-and-write path (reuse, force, a wrong record), and a
run that
resolves its config once."""

from __future__ import annotations

import pytest

from mincd_bench.bench.reporting.records import RunSpec, find_record, run_dir, training_dir
from mincd_bench.bench.running.execute import run_and_write
from tests.bench.fakes import fake_execute


def test_a_record_is_written_once_then_reused_until_forced(results_dir):
    spec = RunSpec("matr", ("chess",), (), data="/nowhere", profile="smoke")
    calls = []

    def executor(spec, progress=True):
        calls.append(progress)
        return fake_execute(spec)

    first = run_and_write(spec, executor, progress=False)
    assert (
        not first.reused
        and calls == [False]
        and find_record(spec).to_json() == first.record.to_json()
    )
    again = run_and_write(spec, executor)
    assert again.reused and calls == [False] and again.record.to_json() == first.record.to_json()
    (training_dir(spec) / "checkpoints").mkdir(parents=True)
    (run_dir(spec) / "stale.txt").write_text("from the first run")
    forced = run_and_write(spec, executor, force=True)
    assert not forced.reused and calls == [False, True]
    assert (
        not training_dir(spec).exists() and not (run_dir(spec) / "stale.txt").exists()
    )  # dropped first


def test_a_record_of_another_run_is_not_written(results_dir):
    spec = RunSpec("matr", ("chess",), (), data="/nowhere", profile="smoke")
    other = RunSpec("matr", ("office",), (), data="/nowhere", profile="smoke")
    with pytest.raises(RuntimeError, match=f"the record of {other.run_id}, not {spec.run_id}"):
        run_and_write(spec, lambda spec, progress=True: fake_execute(other))
    assert find_record(spec) is None and find_record(other) is None


def test_an_oracle_run_resolves_its_config_once(tiny_prepared, results_dir, monkeypatch):
    from mincd_bench import config

    loads, load_config = [], config.load_config
    monkeypatch.setattr(
        config, "load_config", lambda *a, **k: (loads.append(a), load_config(*a, **k))[1]
    )
    spec = RunSpec(
        "oracle",
        (),
        ("chess",),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("oracle.noise_px=1.0",),
    )
    written = run_and_write(spec, progress=False)
    assert loads == [
        ("smoke", ("oracle.noise_px=1.0",))
    ]  # the id's digests and the run share one config
    assert written.record.config == spec.config.to_dict() and written.record.mean["pairs"] == 2.0
