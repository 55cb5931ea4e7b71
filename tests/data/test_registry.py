"""The embedded synthetic defaults: built once per spec, rebuilt when the spec changes, resumed when cut short."""

from __future__ import annotations

import json

import pytest

import mincd_bench.data.prepare as prepare_mod
import mincd_bench.data.synthetic as synthetic_mod
from mincd_bench.data import registry


@pytest.fixture()
def fake_build(tmp_path, monkeypatch):
    """Replaces rendering and preparing by stubs that record their calls and write a prepared marker."""
    monkeypatch.setenv("MINCD_DATA", str(tmp_path))
    calls = {"synth": [], "prepare": []}

    def synthesize(out, dataset, frames, sequences=None, seed=0, progress=True):
        calls["synth"].append((frames, sequences))

    def prepare_dataset(src, dst, opts, progress=True):
        calls["prepare"].append(opts.fragment_stride)
        (dst / "metadata").mkdir(parents=True, exist_ok=True)
        (dst / "metadata" / "train.pkl").write_bytes(b"")
        (dst / "summary.json").write_text(json.dumps({"complete": calls.get("complete", True)}))

    monkeypatch.setattr(synthetic_mod, "synthesize", synthesize)
    monkeypatch.setattr(prepare_mod, "prepare_dataset", prepare_dataset)
    return tmp_path, calls


def test_built_once_then_reused(fake_build):
    home, calls = fake_build
    root = registry.ensure_synthetic("synthetic-7scenes", progress=False)
    assert root == home / "synthetic-7scenes-prepared"
    spec = registry.SYNTHETIC["synthetic-7scenes"]
    assert calls["synth"] == [(spec["frames"], spec["sequences"])]
    assert json.loads((root / registry.SPEC_FILE).read_text())["frames"] == spec["frames"]
    registry.ensure_synthetic("synthetic-7scenes", progress=False)
    assert len(calls["synth"]) == 1 and len(calls["prepare"]) == 1


def test_changed_spec_rebuilds_pairs(fake_build, monkeypatch):
    home, calls = fake_build
    root = registry.ensure_synthetic("synthetic-7scenes", progress=False)
    stale = root / "data" / "old-pair.npy"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"x")
    monkeypatch.setitem(registry.SYNTHETIC, "synthetic-7scenes",
                        {**registry.SYNTHETIC["synthetic-7scenes"], "frames": 600})
    registry.ensure_synthetic("synthetic-7scenes", progress=False)
    assert calls["synth"][-1][0] == 600 and len(calls["prepare"]) == 2
    assert not stale.exists()  # pairs of the old spec are gone, not mixed with the new ones


def test_legacy_folder_without_spec_is_rebuilt(fake_build):
    home, calls = fake_build
    legacy = home / "synthetic-7scenes-prepared"
    (legacy / "metadata").mkdir(parents=True)
    (legacy / "metadata" / "train.pkl").write_bytes(b"")
    (legacy / "summary.json").write_text(json.dumps({"complete": True}))
    registry.ensure_synthetic("synthetic-7scenes", progress=False)
    assert len(calls["prepare"]) == 1 and (legacy / registry.SPEC_FILE).is_file()


def test_interrupted_prepare_resumes_in_place(fake_build):
    home, calls = fake_build
    calls["complete"] = False
    root = registry.ensure_synthetic("synthetic-7scenes", progress=False)
    kept = root / "data" / "done-pair.npy"
    kept.parent.mkdir(parents=True)
    kept.write_bytes(b"x")
    calls["complete"] = True
    registry.ensure_synthetic("synthetic-7scenes", progress=False)
    assert len(calls["prepare"]) == 2 and kept.exists()  # same spec: the prepare resumes, nothing deleted


def test_data_default_command(fake_build, capsys):
    from mincd_bench.cli import main

    home, calls = fake_build
    assert main(["data", "default", "synthetic", "--quiet"]) == 0
    assert str(home / "synthetic-7scenes-prepared") in capsys.readouterr().out
    assert main(["data", "default", "bogus"]) == 2
    assert "expected all, synthetic or one of" in capsys.readouterr().err
