"""The embedded synthetic defaults: built once per spec, rebuilt when the spec changes, resumed when
cut short."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

import mincd_bench.data.prepare as prepare_mod
import mincd_bench.data.synthetic as synthetic_mod
from mincd_bench.data import rates, render_plan, standins
from mincd_bench.errors import InputError


def summary_json(complete: bool) -> str:
    """A summary as `data prepare` writes it (that of the box room), saying complete or not."""
    body = json.loads((Path(__file__).parent / "fixtures" / "prepare-summary.json").read_text())
    return json.dumps({**body, "complete": complete})


@pytest.fixture()
def fake_build(tmp_path, monkeypatch):
    """Replaces rendering and preparing by stubs that record their calls and write a prepared
    marker."""
    monkeypatch.setenv("MINCD_DATA", str(tmp_path))
    calls = {"synth": [], "prepare": []}

    def synthesize(
        out, dataset, frames, sequences=None, seed=0, progress=True, only=None, layout=None
    ):
        calls["synth"].append((frames, sequences))
        calls.setdefault("only", []).append(only)
        calls.setdefault("layout", []).append(layout)

    def prepare_dataset(src, dst, opts, progress=True, sequences=None):
        calls["prepare"].append(opts.fragment_stride)
        calls.setdefault("sequences", []).append(sequences)
        (dst / "metadata").mkdir(parents=True, exist_ok=True)
        (dst / "metadata" / "train.pkl").write_bytes(b"")
        (dst / "summary.json").write_text(summary_json(calls.get("complete", True)))

    monkeypatch.setattr(synthetic_mod, "synthesize", synthesize)
    monkeypatch.setattr(prepare_mod, "prepare_dataset", prepare_dataset)
    return tmp_path, calls


# Every embedded default's spec as the code before typed entries (dicts) gave it: it enters run ids
# and `synthetic-spec.json`, so a changed value here is a new experiment and a rebuilt folder (but
# for the pretraining set's rooms, which only grow: 60 -> 75 at the trunk's step 109200, 75 -> 90 at
# its step 114800, below). The 7-Scenes stand-in is at version 2 (more sequences, below);
# SPEC_7SCENES_V1 is its version 1.
SPEC_7SCENES_V1 = {
    "dataset": "7scenes",
    "frames": 500,
    "sequences": 5,
    "fragment_stride": 5,
    "val_every": 6,
    "voxel": 0.02,
    "seed": 0,
    "renderer_version": "1.0",
}
SPECS_BEFORE = {
    "synthetic-7scenes": {
        **SPEC_7SCENES_V1,
        "version": 2,
        "extra_sequences": {
            "chess": {"train": 19, "test": 8},
            "fire": {"train": 0, "test": 8},
            "heads": {"train": 0, "test": 8},
            "office": {"train": 38, "test": 13},
            "pumpkin": {"train": 0, "test": 8},
            "kitchen": {"train": 19, "test": 8},
            "stairs": {"train": 0, "test": 8},
        },
    },
    "synthetic-rgbdv2-like": {
        "dataset": "rgbdv2-like",
        "frames": 50,
        "fragment_stride": 5,
        "val_every": 0,
        "voxel": 0.02,
        "seed": 0,
        "renderer_version": "1.0",
    },
    "synthetic-scannet-like": {
        "dataset": "scannet-like",
        "frames": 50,
        "fragment_stride": 5,
        "val_every": 0,
        "voxel": 0.02,
        "seed": 0,
        "renderer_version": "1.0",
    },
    "synthetic-realsense-like": {
        "dataset": "realsense-like",
        "frames": 50,
        "fragment_stride": 5,
        "val_every": 0,
        "voxel": 0.02,
        "seed": 0,
        "renderer_version": "1.0",
    },
    "synthetic-pretrain": {
        "dataset": "pretrain",
        "frames": 120,
        "sequences": 2,
        "fragment_stride": 5,
        "val_every": 0,
        "seed": 1,
        "voxel": 0.02,
        "overlap_threshold": 0.4,
        "rooms": 90,
        "renderer_version": "1.0",
    },
}


def test_specs_are_those_of_before():
    """The same value, and the same text where run ids hash it (sorted keys: 5 and 5.0 would
    differ)."""
    assert set(standins.SYNTHETIC) == set(SPECS_BEFORE)
    for name, before in SPECS_BEFORE.items():
        assert standins.synthetic_spec(name) == before
        assert json.dumps(standins.synthetic_spec(name), sort_keys=True) == json.dumps(
            before, sort_keys=True
        )
    assert standins.synthetic_spec("synthetic") == SPECS_BEFORE["synthetic-7scenes"]
    assert standins.synthetic_spec("/data/7scenes-prepared") is None


def test_built_once_then_reused(fake_build):
    home, calls = fake_build
    root = render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert root == home / "synthetic-7scenes-prepared"
    default = standins.SYNTHETIC["synthetic-7scenes"]
    assert calls["synth"] == [(default.frames, default.sequences)]
    assert json.loads((root / render_plan.SPEC_FILE).read_text())["frames"] == default.frames
    render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert len(calls["synth"]) == 1 and len(calls["prepare"]) == 1


def test_a_finished_render_and_prepare_keep_their_rates_for_the_next_estimate(
    fake_build, monkeypatch
):
    home, _ = fake_build
    plan = render_plan.plan_synthetic("synthetic-7scenes", None)
    clock = iter([0.0, 100.0, 100.0, 150.0])  # render 100 s, prepare 50 s
    monkeypatch.setattr(render_plan.time, "perf_counter", lambda: next(clock))
    monkeypatch.setattr(render_plan, "load", lambda: 0.0)
    monkeypatch.setattr(rates, "cores", lambda: 64)  # an idle machine: no slowdown
    render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert rates.rates(home) == rates.Rates(
        100.0 * plan.workers / plan.frames, 50.0 * plan.prepare_processes / plan.fragments, True
    )


def test_changed_spec_rebuilds_pairs(fake_build, monkeypatch):
    home, calls = fake_build
    root = render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    stale = root / "data" / "old-pair.npy"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"x")
    monkeypatch.setitem(
        standins.SYNTHETIC,
        "synthetic-7scenes",
        dataclasses.replace(standins.SYNTHETIC["synthetic-7scenes"], frames=600),
    )
    render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert calls["synth"][-1][0] == 600 and len(calls["prepare"]) == 2
    assert not stale.exists()  # pairs of the old spec are gone, not mixed with the new ones


@pytest.mark.parametrize("key", ["version", "renderer_version"])
def test_a_folder_of_a_later_version_is_refused_and_kept(fake_build, monkeypatch, key):
    home, calls = fake_build
    root = render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    pair = root / "data" / "later-pair.npy"
    pair.parent.mkdir(parents=True)
    pair.write_bytes(b"x")
    spec = json.loads((root / render_plan.SPEC_FILE).read_text())
    later = 9 if key == "version" else "9.0"
    (root / render_plan.SPEC_FILE).write_text(json.dumps({**spec, key: later}))
    with pytest.raises(InputError) as err:
        render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    what = "stand-in" if key == "version" else "renderer"
    assert str(err.value) == (
        f"{root / render_plan.SPEC_FILE}: expected the {what} version of this code "
        f"({spec.get(key) or 1}) or an earlier one, found {later}: prepared by a later "
        "mincd-bench; give this checkout a data root of its own (MINCD_DATA) so that nothing "
        "there is rebuilt"
    )
    assert pair.read_bytes() == b"x" and len(calls["prepare"]) == 1  # nothing deleted or redone


def test_legacy_folder_without_spec_is_rebuilt(fake_build):
    home, calls = fake_build
    legacy = home / "synthetic-7scenes-prepared"
    (legacy / "metadata").mkdir(parents=True)
    (legacy / "metadata" / "train.pkl").write_bytes(b"")
    (legacy / "summary.json").write_text(summary_json(True))
    render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert len(calls["prepare"]) == 1 and (legacy / render_plan.SPEC_FILE).is_file()


def test_interrupted_prepare_resumes_in_place(fake_build):
    home, calls = fake_build
    calls["complete"] = False
    root = render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    kept = root / "data" / "done-pair.npy"
    kept.parent.mkdir(parents=True)
    kept.write_bytes(b"x")
    calls["complete"] = True
    render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert (
        len(calls["prepare"]) == 2 and kept.exists()
    )  # same spec: the prepare resumes, nothing deleted


def test_data_default_command(fake_build, capsys):
    from mincd_bench.cli import main

    home, calls = fake_build
    assert main(["data", "default", "synthetic", "--quiet"]) == 0
    assert str(home / "synthetic-7scenes-prepared") in capsys.readouterr().out
    assert main(["data", "default", "bogus"]) == 2
    assert "expected all, synthetic or one of" in capsys.readouterr().err


# ------------------------------------------------------------------------- only what a run reads

OFFICE_RUN = {
    "train": ("office",),
    "test": None,
}  # `run --method matr --train office` (tests every scene)


def test_plan_of_a_first_office_run(tmp_path, monkeypatch):
    """From nothing, `run --method matr --train office` reads office's 56 sequences (42 train,
    14 test) and the 9 test sequences of each of the six other scenes: 11000 of the 17200 frames
    (chess and kitchen 32 sequences, fire, heads, pumpkin, stairs 13, office 56), 110 x 16
    fragments."""
    monkeypatch.setenv("MINCD_DATA", str(tmp_path))
    plan = render_plan.plan_synthetic("synthetic", OFFICE_RUN)
    assert (plan.frames, plan.total_frames, plan.fragments, len(plan.prepare), plan.full) == (
        11000,
        17200,
        1760,
        110,
        False,
    )
    assert render_plan.plan_synthetic("synthetic", None).frames == 17200
    assert render_plan.plan_synthetic("synthetic", {"test": ("office",)}).render == {
        ("office", k): 100 for k in range(5, 19)
    }
    monkeypatch.setattr(render_plan, "load", lambda: 0.0)  # an idle machine
    assert plan.describe().splitlines() == [
        f"synthetic-7scenes: rendering 11000 of its 17200 frames, the 110 sequences asked for "
        f"(chess, fire, heads, pumpkin, kitchen, stairs 5-13; office 1-56), at 640x480 in 2 "
        f"processes into {tmp_path}/synthetic-7scenes",
        f"  then preparing 1760 fragments (110 sequences) into "
        f"{tmp_path}/synthetic-7scenes-prepared",
        f"  about 28 min here (rates of a 2-core CPU, none measured here: 0.19 s per frame, "
        f"0.70 s per fragment, per process, with a load of 0.0 on {rates.cores()} cores now); "
        f"safe to interrupt: a rerun continues where it stopped",
    ]
    # 11000 frames and 1760 fragments on 2 processes, 7 scenes built, the processes started
    assert plan.estimate_s(0.0) == 8.0 + (11000 * 0.19 + 8 * 1.5) / 2 + 1760 * 0.70 / 2


def test_the_estimate_uses_the_rate_measured_here_and_the_load_now(tmp_path, monkeypatch):
    """A render of 1000 frames in 200 s on 2 processes beside a load of 2 (on 2 cores: each process
    at half speed) is 0.2 s a frame idle; beside a load of 1 it takes 1.5x that."""
    monkeypatch.setenv("MINCD_DATA", str(tmp_path))
    monkeypatch.setattr(rates, "cores", lambda: 2)
    rates.record(tmp_path, "render_s_per_frame", 200.0, 1000, 2, 2.0)
    rates.record(tmp_path, "prepare_s_per_fragment", 50.0, 100, 2, 0.0)
    assert rates.rates(tmp_path) == rates.Rates(0.2, 1.0, True)
    plan = render_plan.plan_synthetic("synthetic", OFFICE_RUN)
    assert plan.estimate_s(1.0) == 8.0 + (11000 * 0.2 + 8 * 1.5) / 2 * 1.5 + 1760 * 1.0 / 2 * 1.5
    assert plan.estimate_s(0.0) == 8.0 + (11000 * 0.2 + 8 * 1.5) / 2 + 1760 * 1.0 / 2
    monkeypatch.setattr(rates, "machine", lambda: "another CPU")  # its rates are not this one's
    assert rates.rates(tmp_path) == rates.Rates()


def test_unknown_scene_is_an_error_before_anything_is_rendered(tmp_path, monkeypatch):
    from mincd_bench.errors import InputError

    monkeypatch.setenv("MINCD_DATA", str(tmp_path))
    with pytest.raises(InputError, match="expected a scene of synthetic-7scenes"):
        render_plan.plan_synthetic("synthetic", {"train": ("bogus",)})
    assert list(tmp_path.iterdir()) == []


def test_announced_before_rendering_then_only_the_asked_sequences(fake_build, capsys, monkeypatch):
    home, calls = fake_build
    seen = []
    fake = synthetic_mod.synthesize
    monkeypatch.setattr(
        synthetic_mod,
        "synthesize",
        lambda *a, **k: (seen.append(capsys.readouterr().out), fake(*a, **k)),
    )
    root = render_plan.ensure_synthetic("synthetic", progress=True, need=OFFICE_RUN)
    assert seen[0].startswith("synthetic-7scenes: rendering 11000 of its 17200 frames")
    assert "safe to interrupt: a rerun continues where it stopped" in seen[0]
    office = {("office", k) for k in range(1, 57)}
    others = {
        (s, k)
        for s in ("chess", "fire", "heads", "pumpkin", "kitchen", "stairs")
        for k in range(5, 14)
    }
    assert calls["only"] == [office | others]
    assert (
        calls["layout"][0] == standins.SYNTHETIC["synthetic-7scenes"].layout()
    )  # the grown splits
    assert len(calls["sequences"][0]) == 110 and "office/seq-01" in calls["sequences"][0]
    assert json.loads((root / render_plan.PARTS_FILE).read_text())["sequences"] == sorted(
        calls["sequences"][0]
    )
    summary = json.loads((root / "summary.json").read_text())
    assert (summary["complete"], summary["sequences_prepared"], summary["sequences"]) == (
        False,
        110,
        172,
    )
    # what is there is not asked again; a run on chess renders chess's 23 train sequences only
    render_plan.ensure_synthetic("synthetic", progress=False, need={"test": ("office",)})
    assert len(calls["synth"]) == 1
    render_plan.ensure_synthetic("synthetic", progress=False, need={"train": ("chess",)})
    chess_train = [*range(1, 5), *range(14, 33)]
    assert calls["only"][1] == {("chess", k) for k in chess_train}
    assert calls["sequences"][1] == [f"chess/seq-{k:02d}" for k in chess_train]
    # everything: the 39 sequences not prepared yet (fire, heads, pumpkin, stairs 1-4, kitchen's 23
    # train sequences), and nothing of the 133 that are (their frames may be gone), after which the
    # folder is complete
    render_plan.ensure_synthetic("synthetic", progress=False)
    rest = {(s, k) for s in ("fire", "heads", "pumpkin", "stairs") for k in range(1, 5)} | {
        ("kitchen", k) for k in (*range(1, 5), *range(14, 33))
    }
    assert calls["only"][2] == rest and len(rest) == 39
    assert sorted(calls["sequences"][2]) == sorted(f"{s}/seq-{k:02d}" for s, k in rest)
    assert (
        not (root / render_plan.PARTS_FILE).exists()
        and render_plan.plan_synthetic("synthetic", None).done
    )


@pytest.fixture()
def pretrain_rooms(monkeypatch):
    """Sets the pretraining set's rooms per style (its spec and its scenes) to what it is given."""
    from mincd_bench.data.synthetic import catalogue

    def rooms(n: int):
        monkeypatch.setattr(catalogue, "PRETRAIN_ROOMS", n)
        monkeypatch.setattr(
            catalogue,
            "PRETRAIN_SCENES",
            tuple(f"{style}-r{k}" for style in catalogue.PRETRAIN_STYLES for k in range(n)),
        )

    return rooms


def test_a_grown_pretraining_set_prepares_only_its_new_rooms(fake_build, pretrain_rooms):
    """More rooms a style is the same set grown (a room renders the same whatever the count): the
    rooms prepared stay, whose frames may be gone, and only the new ones are rendered and prepared.
    Fewer rooms, or any other change of the spec, is another set: rebuilt."""
    home, calls = fake_build
    pretrain_rooms(5)
    root = render_plan.ensure_synthetic("synthetic-pretrain", progress=False)
    assert (calls["only"], calls["sequences"]) == ([None], [None])
    pretrain_rooms(6)
    plan = render_plan.plan_synthetic("synthetic-pretrain")
    new = {
        (f"{style}-r5", k)
        for style in (
            "chess",
            "fire",
            "heads",
            "office",
            "pumpkin",
            "kitchen",
            "stairs",
            "rgbdv2-like",
            "scannet-like",
            "realsense-like",
        )
        for k in (1, 2)
    }
    assert (
        not plan.rebuild and set(plan.prepare) == set(plan.render) == new and len(plan.parts) == 100
    )
    kept = root / "data" / "kept-pair.npy"
    kept.parent.mkdir(parents=True)
    kept.write_bytes(b"x")
    render_plan.ensure_synthetic("synthetic-pretrain", progress=False)
    assert calls["only"][1] == new and sorted(calls["sequences"][1]) == sorted(
        f"{s}/seq-0{k}" for s, k in new
    )
    assert kept.exists() and json.loads((root / render_plan.SPEC_FILE).read_text())["rooms"] == 6
    assert (
        not (root / render_plan.PARTS_FILE).exists()
        and render_plan.plan_synthetic("synthetic-pretrain").done
    )
    pretrain_rooms(5)
    assert render_plan.plan_synthetic("synthetic-pretrain").rebuild
    pretrain_rooms(7)
    spec = json.loads((root / render_plan.SPEC_FILE).read_text())
    (root / render_plan.SPEC_FILE).write_text(json.dumps({**spec, "voxel": 0.01}))
    assert render_plan.plan_synthetic("synthetic-pretrain").rebuild


def test_a_complete_folder_from_before_is_not_touched(fake_build):
    """The folders the full prepare wrote (no parts file, summary complete) count as complete."""
    home, calls = fake_build
    root = render_plan.ensure_synthetic("synthetic-7scenes", progress=False)
    assert render_plan.plan_synthetic("synthetic", OFFICE_RUN).done
    render_plan.ensure_synthetic("synthetic", progress=False, need=OFFICE_RUN)
    assert len(calls["synth"]) == 1 and not (root / render_plan.PARTS_FILE).exists()


@pytest.fixture()
def tiny_render(tmp_path, monkeypatch):
    """The 7-Scenes stand-in shrunk to 15 tiny frames a sequence, so that a test renders and
    prepares it for real under ``tmp_path``; returns the folder its frames are rendered into."""
    import functools

    monkeypatch.setenv("MINCD_DATA", str(tmp_path))
    monkeypatch.setitem(
        standins.SYNTHETIC,
        "synthetic-7scenes",
        standins.SyntheticDefault(
            "7scenes", frames=15, sequences=3, fragment_stride=5, val_every=0, voxel=0.05
        ),
    )
    monkeypatch.setattr(
        synthetic_mod,
        "synthesize",
        functools.partial(synthetic_mod.synthesize, _image_size=(48, 64), _workers=1),
    )
    return tmp_path / "synthetic-7scenes"


def test_sequence_by_sequence_gives_the_pairs_of_one_full_prepare(tiny_render, tmp_path):
    """Real rendering (tiny frames) and preparing: office's run, then chess's, give the same pairs
    as one prepare of the same frames."""
    import pickle

    import numpy as np

    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import available_scenes

    root = render_plan.ensure_synthetic(
        "synthetic", progress=False, need={"train": ("office",), "test": ("office", "chess")}
    )
    raw = tiny_render
    assert sorted(str(p.relative_to(raw)) for p in raw.glob("*/seq-*")) == [
        "chess/seq-03",
        "office/seq-01",
        "office/seq-02",
        "office/seq-03",
    ]
    assert available_scenes(root) == {"train": ["office"], "val": [], "test": ["chess", "office"]}
    render_plan.ensure_synthetic("synthetic", progress=False, need={"train": ("chess",)})
    assert available_scenes(root) == {
        "train": ["chess", "office"],
        "val": [],
        "test": ["chess", "office"],
    }
    whole = prepare_dataset(
        raw, tmp_path / "whole", PrepareOptions(fragment_stride=5, val_every=0, voxel=0.05)
    )
    assert whole.pairs == json.loads((root / "summary.json").read_text())["pairs"]
    for split in ("train", "test"):
        ours = pickle.loads((root / "metadata" / f"{split}.pkl").read_bytes())
        theirs = pickle.loads((tmp_path / "whole" / "metadata" / f"{split}.pkl").read_bytes())
        assert [e["cloud_file"] for e in ours] == [e["cloud_file"] for e in theirs] and ours
        for a, b in zip(ours, theirs, strict=False):
            assert (
                np.array_equal(a["cloud_to_image"], b["cloud_to_image"])
                and a["overlap"] == b["overlap"]
            )
            assert (root / "data" / a["cloud_file"]).read_bytes() == (
                tmp_path / "whole" / "data" / b["cloud_file"]
            ).read_bytes()


def test_a_prepared_sequence_needs_no_frames(tiny_render):
    """Real rendering (tiny frames): once office's sequences are prepared, its rendered frames can
    go (the pretraining set's frames take several times the disk of its prepared pairs). A rerun
    asks nothing of them, and a later run that adds chess renders and prepares chess alone and
    keeps office's pairs, every file they name still there."""
    import shutil

    from mincd_bench.data.prepared import available_scenes, load_pairs

    def contents(pairs):
        return [
            (
                p.pair_id,
                p.image_file.read_bytes(),
                p.depth_file.read_bytes(),
                p.cloud_file.read_bytes(),
            )
            for p in pairs
        ]

    office, raw = {"train": ("office",), "test": ("office",)}, tiny_render
    root = render_plan.ensure_synthetic("synthetic", progress=False, need=office)
    before = contents(load_pairs(root, "train"))
    shutil.rmtree(raw / "office")
    assert render_plan.plan_synthetic("synthetic", office).done
    render_plan.ensure_synthetic("synthetic", progress=False, need={"train": ("office", "chess")})
    assert sorted(str(p.relative_to(raw)) for p in raw.glob("*/seq-*")) == [
        "chess/seq-01",
        "chess/seq-02",
    ]
    assert available_scenes(root) == {"train": ["chess", "office"], "val": [], "test": ["office"]}
    assert contents(load_pairs(root, "train", ["office"])) == before and before


def test_an_interrupted_partial_prepare_is_prepared_again(fake_build, monkeypatch):
    home, calls = fake_build
    fake = prepare_mod.prepare_dataset

    def cut_short(*a, **k):
        fake(*a, **k)  # writes the pairs and a summary that says complete, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(prepare_mod, "prepare_dataset", cut_short)
    with pytest.raises(KeyboardInterrupt):
        render_plan.ensure_synthetic("synthetic", progress=False, need=OFFICE_RUN)
    assert not render_plan.plan_synthetic("synthetic", OFFICE_RUN).done
    monkeypatch.setattr(prepare_mod, "prepare_dataset", fake)
    render_plan.ensure_synthetic("synthetic", progress=False, need=OFFICE_RUN)
    assert len(calls["prepare"]) == 2 and calls["sequences"][0] == calls["sequences"][1]
    assert render_plan.plan_synthetic("synthetic", OFFICE_RUN).done


def test_a_folder_of_an_older_prepared_format_counts_as_unprepared_so_a_run_upgrades_it(tmp_path):
    folder = tmp_path / "synthetic-7scenes-prepared"
    (folder / "metadata").mkdir(parents=True)
    (folder / "metadata" / "train.pkl").write_bytes(b"")
    (folder / render_plan.PARTS_FILE).write_text(json.dumps({"sequences": ["office/seq-01"]}))
    (folder / "prepare.json").write_text(
        json.dumps({"format_version": prepare_mod.PREPARED_FORMAT})
    )
    assert render_plan._prepared_parts("synthetic-7scenes", folder, None) == {"office/seq-01"}
    (folder / "prepare.json").write_text(
        json.dumps({"format_version": prepare_mod.PREPARED_FORMAT - 1})
    )
    assert render_plan._prepared_parts("synthetic-7scenes", folder, None) == set()
