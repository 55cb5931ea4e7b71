"""data prepare: fragment geometry against known poses, splits, resumability, bad input, real mini
data."""

from __future__ import annotations

import json
import os
import pickle
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from mincd_bench.cli import main
from mincd_bench.data import prepare, readers, sevenscenes
from mincd_bench.data.check import alignment_residual
from mincd_bench.data.io import read_depth, read_pose
from mincd_bench.data.prepared import load_pairs
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, inverse_transform
from tests.data.box_room import PILLAR, ROOM, make_dataset

MINI = Path(__file__).resolve().parents[3] / "shared" / "data" / "7scenes-redkitchen-mini"
SMALL = prepare.PrepareOptions(fragment_frames=4, voxel=0.0, val_every=2)


def _surface_distance(points: np.ndarray) -> np.ndarray:
    """Distance (m) of world points to the box room's walls or pillar."""
    walls = np.minimum(points - ROOM[0], ROOM[1] - points).min(axis=1)
    outside = np.maximum(np.maximum(PILLAR[0] - points, points - PILLAR[1]), 0.0)
    return np.minimum(np.abs(walls), np.linalg.norm(outside, axis=1))


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("raw") / "boxroom", frames=12)


@pytest.fixture(scope="module")
def out(raw, tmp_path_factory) -> Path:
    dst = tmp_path_factory.mktemp("prep") / "out"
    prepare.prepare_dataset(raw, dst, SMALL)
    return dst


def test_fragment_starts_and_image_index():
    assert prepare.fragment_starts(12, 4, 4) == [0, 4, 8]
    assert prepare.fragment_starts(13, 4, 2) == [0, 2, 4, 6, 8]
    assert prepare.fragment_starts(3, 4, 4) == [0] and prepare.fragment_starts(0, 4, 4) == []
    assert prepare.image_index("middle", 25) == 12 and prepare.image_index("first", 25) == 0
    assert prepare.image_index("3", 4) == 3
    with pytest.raises(InputError, match="--image-offset"):
        prepare.image_index("4", 4)
    with pytest.raises(InputError, match="middle, first or a frame index"):
        prepare.image_index("centre", 4)


def test_voxel_centroids_are_exact_and_chunk_independent():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (5000, 3))
    cells = np.floor(pts / 0.25).astype(int)
    _, inv = np.unique(cells, axis=0, return_inverse=True)
    inv = inv.ravel()
    brute = (
        np.stack([np.bincount(inv, weights=pts[:, j]) for j in range(3)], 1)
        / np.bincount(inv)[:, None]
    )
    acc = prepare.VoxelCentroids(0.25)
    for chunk in np.array_split(pts, 7):
        acc.add(chunk)
    got = acc.result().astype(np.float64)
    order = lambda a: a[np.lexsort(a.T)]  # noqa: E731
    np.testing.assert_allclose(order(got), order(brute), atol=1e-6)
    keep_all = prepare.VoxelCentroids(0.0)
    keep_all.add(pts)
    assert keep_all.result().shape == (5000, 3)


def test_pairs_geometry_against_known_poses(raw, out):
    pairs = {s: load_pairs(out, s) for s in ("train", "val", "test")}
    # 2 scenes: seq-01 (train) 3 fragments of which #1 -> val; seq-02 (test) 3 fragments
    assert {s: len(p) for s, p in pairs.items()} == {"train": 4, "val": 2, "test": 6}
    entries = pickle.loads((out / "metadata" / "train.pkl").read_bytes())
    assert {
        "image_file",
        "depth_file",
        "cloud_file",
        "cloud_to_image",
        "overlap",
        "scene_name",
        "intrinsics",
        "dataset",
        "pair_id",
        "frame_ids",
        "seq_name",
    } <= set(entries[0])
    for pair, entry in zip(pairs["train"], entries, strict=False):
        seq_dir = raw / pair.scene / entry["seq_name"]
        first = read_pose(seq_dir / f"frame-{entry['frame_ids'][0]}.pose.txt")
        image = read_pose(seq_dir / f"frame-{entry['image_frame']}.pose.txt")
        assert entry["image_frame"] == entry["frame_ids"][2]  # middle of 4
        np.testing.assert_allclose(
            pair.cloud_to_camera, inverse_transform(image) @ first, atol=1e-12
        )
        assert not np.allclose(pair.cloud_to_camera, np.eye(4), atol=1e-3)
        cloud = np.load(pair.cloud_file)
        assert cloud.dtype == np.float32 and cloud.shape[1] == 3 and len(cloud) > 1000
        # fragment in the first camera's frame: moved to the world it lies on the room's surfaces
        assert (
            np.percentile(_surface_distance(apply_transform(cloud.astype(np.float64), first)), 99)
            < 2e-3
        )
        depth = read_depth(pair.depth_file)
        assert pair.overlap == pytest.approx(
            prepare.fragment_overlap(cloud, pair.cloud_to_camera, depth, pair.intrinsics)
        )
        assert 0.5 <= pair.overlap <= 1.0
        # GT aligns the fragment with the image's back-projected depth better than a 5 cm-off pose
        good = alignment_residual(cloud, pair.cloud_to_camera, depth, pair.intrinsics)
        off = pair.cloud_to_camera.copy()
        off[:3, 3] += 0.05
        assert good < 0.5 * alignment_residual(cloud, off, depth, pair.intrinsics)
        assert (
            os.stat(pair.image_file).st_ino
            == os.stat(seq_dir / Path(entry["image_file"]).name).st_ino
        )
    assert (out / "data" / "chess" / "camera-intrinsics.txt").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["pairs"] == {"train": 4, "val": 2, "test": 6}
    assert summary["scenes"]["office"]["val"] == {"fragments": 1, "pairs": 1}
    assert (
        summary["provenance"]["synthetic"] is False
        and summary["provenance"]["dataset"] == "7scenes"
    )
    assert summary["provenance"]["parameters"]["fragment_frames"] == 4


def test_first_image_offset_stride_and_threshold(raw, tmp_path):
    opts = replace(SMALL, image_offset="first", fragment_stride=2, val_every=0)
    summary = prepare.prepare_dataset(raw, tmp_path / "first", opts, scenes=["chess"])
    assert summary.fragments == {"train": 5, "val": 0, "test": 5}
    for pair in load_pairs(tmp_path / "first", "train"):
        np.testing.assert_allclose(pair.cloud_to_camera, np.eye(4), atol=1e-12)
    strict = prepare.prepare_dataset(
        raw, tmp_path / "strict", replace(SMALL, overlap_threshold=0.95), scenes=["chess"]
    )
    assert strict.fragments["train"] + strict.fragments["val"] == 3
    assert 0 < sum(strict.pairs.values()) < sum(strict.fragments.values())
    assert strict.overlap_kept.min >= 0.95


def test_rerun_skips_written_pairs_and_refuses_other_parameters(raw, out, monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("a written pair was prepared again")

    monkeypatch.setattr(prepare, "_prepare_fragment", boom)
    summary = prepare.prepare_dataset(raw, out, SMALL)
    assert summary.complete and sum(summary.pairs.values()) == 12
    with pytest.raises(InputError, match=r"prepare\.json: .*voxel 0\.0 -> 0\.02"):
        prepare.prepare_dataset(raw, out, replace(SMALL, voxel=0.02))


def test_interrupted_run_keeps_pairs_and_resumes(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(
        os, "cpu_count", lambda: 1
    )  # one process: the sequences in order, the spy below sees them
    raw = make_dataset(tmp_path / "raw", frames=12)
    bad = raw / "office" / "seq-02" / "frame-000009.depth.png"
    good_bytes = bad.read_bytes()
    bad.write_bytes(b"\x89PNG\r\n\x1a\n broken")
    args = [
        "data",
        "prepare",
        str(raw),
        "--out",
        str(tmp_path / "out"),
        "--fragment-frames",
        "4",
        "--voxel",
        "0",
        "--val-every",
        "2",
    ]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("error: ")
        and "frame-000009.depth.png" in err
        and "\n" not in err
        and "Traceback" not in err
    )
    kept = {s: load_pairs(tmp_path / "out", s) for s in ("train", "val", "test")}
    assert sum(len(p) for p in kept.values()) == 11  # every pair before the broken fragment
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["complete"] is False
    mtimes = {p.cloud_file: p.cloud_file.stat().st_mtime_ns for ps in kept.values() for p in ps}

    bad.write_bytes(good_bytes)
    calls = []
    real = prepare._prepare_fragment
    monkeypatch.setattr(
        prepare,
        "_prepare_fragment",
        lambda *a, **k: calls.append(a[2][0].frame_id) or real(*a, **k),
    )
    assert main(args) == 0
    assert calls == ["000008"]  # only the fragment that had failed
    assert sum(len(load_pairs(tmp_path / "out", s)) for s in ("train", "val", "test")) == 12
    assert all(f.stat().st_mtime_ns == t for f, t in mtimes.items())

    lost = next(iter(mtimes))  # a pair whose cloud was deleted is redone, the rest stay
    lost.unlink()
    calls.clear()
    assert main(args) == 0
    assert len(calls) == 1 and lost.is_file()


def _cli_error(args, capsys) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_bad_inputs_give_one_line_errors(tmp_path, capsys):
    def opts(name):
        return ["--out", str(tmp_path / "out" / name), "--fragment-frames", "4", "--voxel", "0"]

    assert "absent: expected a dataset folder, found nothing" in _cli_error(
        ["data", "prepare", str(tmp_path / "absent"), *opts("absent")], capsys
    )

    raw = make_dataset(tmp_path / "size", scenes=("chess",), seqs=1, frames=4)
    colour = raw / "chess" / "seq-01" / "frame-000002.color.png"  # the middle (image) frame
    cv2.imwrite(str(colour), np.zeros((24, 32, 3), np.uint8))
    err = _cli_error(["data", "prepare", str(raw), *opts("size")], capsys)
    assert (
        "frame-000002.color.png: expected the size of its depth frame-000002.depth.png" in err
        and "64x48" in err
    )

    colour.write_bytes(b"garbage")
    err = _cli_error(["data", "prepare", str(raw), *opts("garbage")], capsys)
    assert (
        "frame-000002.color.png: expected an image (PNG/JPEG), file is not a readable image" in err
    )

    raw = make_dataset(tmp_path / "pose", scenes=("chess",), seqs=1, frames=4)
    np.savetxt(raw / "chess" / "seq-01" / "frame-000001.pose.txt", np.diag([1.0, 1.0, 2.0, 1.0]))
    assert "frame-000001.pose.txt: expected a rigid 4x4 transform" in _cli_error(
        ["data", "prepare", str(raw), *opts("pose")], capsys
    )
    np.savetxt(raw / "chess" / "seq-01" / "frame-000001.pose.txt", np.eye(3))
    assert (
        "frame-000001.pose.txt: expected a 4x4 pose (4x4 numbers), found 9 numbers"
        in _cli_error(["data", "prepare", str(raw), *opts("pose3")], capsys)
    )

    raw = make_dataset(tmp_path / "empty", scenes=("chess",), seqs=1, frames=4)
    for i in range(4):
        cv2.imwrite(
            str(raw / "chess" / "seq-01" / f"frame-{i:06d}.depth.png"),
            np.full((48, 64), 65535, np.uint16),
        )
    assert "empty fragment" in _cli_error(["data", "prepare", str(raw), *opts("empty")], capsys)

    raw = make_dataset(tmp_path / "scene", scenes=("chess",), seqs=1, frames=4)
    assert "pumpkin: expected one of the scenes present (chess)" in _cli_error(
        ["data", "prepare", str(raw), *opts("scene"), "--scenes", "pumpkin"], capsys
    )
    assert "--format: expected one of auto, 7scenes" in _cli_error(
        ["data", "prepare", str(raw), *opts("fmt"), "--format", "kinect"], capsys
    )
    assert "--fragment-frames: expected an integer >= 1" in _cli_error(
        ["data", "prepare", str(raw), *opts("zero"), "--fragment-frames", "0"], capsys
    )


def test_a_depth_of_another_size_than_its_colour_is_never_fused(tmp_path, capsys):
    raw = make_dataset(tmp_path / "raw", scenes=("chess",), seqs=1, frames=4)
    seq = raw / "chess" / "seq-01"
    depth = cv2.imread(
        str(seq / "frame-000001.depth.png"), cv2.IMREAD_UNCHANGED
    )  # not the image frame (2)
    cv2.imwrite(
        str(seq / "frame-000001.depth.png"),
        cv2.resize(depth, (128, 96), interpolation=cv2.INTER_NEAREST),
    )
    err = _cli_error(
        [
            "data",
            "prepare",
            str(raw),
            "--out",
            str(tmp_path / "out"),
            "--fragment-frames",
            "4",
            "--voxel",
            "0",
        ],
        capsys,
    )
    assert err == (
        f"error: {seq / 'frame-000001.color.png'}: expected the size of its depth "
        f"frame-000001.depth.png (128x96), found 64x48"
    )
    assert not (tmp_path / "out" / "data" / "chess" / "seq-01" / "cloud-000000.npy").exists()


def test_a_format_added_to_formats_plugs_in_and_nonrelease_depth_is_rewritten(
    raw, tmp_path, monkeypatch
):
    def read_short_range(root):
        seqs = sevenscenes.read_7scenes(root)
        for seq in seqs:
            seq.dataset = "short-range"
            seq.frames = [replace(f, max_depth=2.0, depth_invalid=(0,)) for f in seq.frames]
        return seqs

    monkeypatch.setitem(
        readers.FORMATS,
        "short-range",
        readers.Format(
            "short-range", read_short_range, lambda root: False, {"overlap_threshold": 0.2}
        ),
    )
    summary = prepare.prepare_dataset(
        raw, tmp_path / "sr", replace(SMALL, format="short-range"), scenes=["chess"]
    )
    assert summary.provenance.parameters["overlap_threshold"] == 0.2
    assert summary.provenance.dataset == "short-range"
    pair = load_pairs(tmp_path / "sr", "test")[0]
    assert pair.dataset == "short-range"
    depth = read_depth(pair.depth_file)
    source = raw / "chess" / pair.seq_name / pair.depth_file.name
    assert os.stat(pair.depth_file).st_ino != os.stat(source).st_ino  # rewritten, not linked
    assert depth.max() <= 2.0 and (depth > 0).any()
    np.testing.assert_array_equal(depth > 0, read_depth(source, max_depth=2.0, invalid=(0,)) > 0)


@pytest.mark.skipif(not MINI.is_dir(), reason=f"real 7-Scenes mini data not found at {MINI}")
def test_real_mini_data_one_fragment(tmp_path):
    seq = tmp_path / "mini" / "redkitchen" / "seq-01"
    seq.mkdir(parents=True)
    os.symlink(
        MINI / "redkitchen" / "camera-intrinsics.txt",
        tmp_path / "mini" / "redkitchen" / "camera-intrinsics.txt",
    )
    for i in range(0, 50, 2):
        for kind in ("color.jpg", "depth.png", "pose.txt"):
            os.symlink(
                MINI / "redkitchen" / "seq-01" / f"frame-{i:06d}.{kind}",
                seq / f"frame-{i:06d}.{kind}",
            )
    summary = prepare.prepare_dataset(
        tmp_path / "mini", tmp_path / "out", prepare.PrepareOptions(voxel=0.02)
    )
    assert summary.pairs["train"] == 1
    (pair,) = load_pairs(tmp_path / "out", "train")
    assert pair.overlap >= 0.5 and pair.image_file.name == "frame-000024.color.jpg"
    cloud = np.load(pair.cloud_file)
    depth = read_depth(pair.depth_file)
    residual = alignment_residual(cloud, pair.cloud_to_camera, depth, pair.intrinsics)
    assert residual < 0.015
    off = pair.cloud_to_camera.copy()
    off[:3, 3] += 0.05
    assert alignment_residual(cloud, off, depth, pair.intrinsics) > 2 * residual


def test_synthetic_manifest_sets_provenance_and_threshold(tmp_path):
    raw = make_dataset(tmp_path / "raw", scenes=("kitchen",), seqs=1, frames=4, splits=False)
    (raw / "dataset.json").write_text(
        json.dumps(
            {"dataset": "synthetic-rgbdv2-like", "synthetic": True, "overlap_threshold": 0.3}
        )
    )
    summary = prepare.prepare_dataset(raw, tmp_path / "out", SMALL)
    assert summary.dataset == "synthetic-rgbdv2-like" and summary.synthetic is True
    assert summary.provenance.parameters["overlap_threshold"] == 0.3
    assert load_pairs(tmp_path / "out", "train")[0].dataset == "synthetic-rgbdv2-like"
    summary = prepare.prepare_dataset(raw, tmp_path / "out2", replace(SMALL, overlap_threshold=0.6))
    assert summary.provenance.parameters["overlap_threshold"] == 0.6


def test_reader_option_parsing():
    from mincd_bench.commands.prepare import parse_reader_options
    from mincd_bench.errors import InputError

    assert parse_reader_options(["split=all-test", "depth_scale=4000"]) == {
        "split": "all-test",
        "depth_scale": 4000,
    }
    with pytest.raises(InputError, match="KEY=VALUE"):
        parse_reader_options(["split"])


def test_raw_poses_off_so3_give_a_folder_that_passes_its_own_check_and_the_oracle(
    tmp_path, results_dir, capsys
):
    """Item 1 of issue 12: each raw rotation scaled by 1 - 2e-4 (|det R - 1| = 6e-4, |R^T R - I| =
    4e-4, inside the reader's 1e-3) composes to det 0.9988 unless prepare projects onto SE(3)."""
    from mincd_bench.bench.reporting.records import RunSpec
    from mincd_bench.bench.running.execute import execute
    from mincd_bench.data.io import check_rigid

    raw = make_dataset(tmp_path / "raw", scenes=("chess",), frames=8)
    for pose_file in sorted(raw.glob("chess/seq-*/frame-*.pose.txt")):
        pose = np.loadtxt(pose_file)
        pose[:3, :3] *= 1 - 2e-4
        np.savetxt(pose_file, pose)
        check_rigid(
            read_pose(pose_file), pose_file
        )  # each raw pose still passes the reader's check
    out = tmp_path / "out"
    prepare.prepare_dataset(raw, out, replace(SMALL, val_every=0))
    for split in ("train", "test"):
        for entry in pickle.loads((out / "metadata" / f"{split}.pkl").read_bytes()):
            rot = entry["cloud_to_image"][:3, :3]
            assert (
                np.abs(rot.T @ rot - np.eye(3)).max() < 1e-12
                and abs(np.linalg.det(rot) - 1) < 1e-12
            )
    assert main(["data", "check", str(out)]) == 0
    assert "ok" in capsys.readouterr().out
    record = execute(
        RunSpec(
            "oracle",
            (),
            (),
            data=str(out),
            profile="smoke",
            seed=0,
            overrides=("oracle.noise_px=0.0", "oracle.outliers=0.0"),
        ),
        progress=False,
    )
    assert record.mean["pairs"] == 2 and record.mean["IR"] == 1.0 and record.mean["RR@0.05"] == 1.0


@pytest.mark.skipif(not MINI.is_dir(), reason=f"real 7-Scenes mini data not found at {MINI}")
def test_real_poses_off_so3_pass_check_and_the_oracle(tmp_path, results_dir, capsys):
    """Item 1 of issue 12 on real frames: 7-Scenes poses (~3e-4 off SO(3)) scaled by 1 - 2e-4 stay
    inside the reader's 1e-3, compose beyond it (det 0.9985 before the fix), and must still pass."""
    from mincd_bench.bench.reporting.records import RunSpec
    from mincd_bench.bench.running.execute import execute

    seq = tmp_path / "mini" / "redkitchen" / "seq-01"
    seq.mkdir(parents=True)
    os.symlink(
        MINI / "redkitchen" / "camera-intrinsics.txt",
        tmp_path / "mini" / "redkitchen" / "camera-intrinsics.txt",
    )
    for i in range(0, 100, 2):
        for kind in ("color.jpg", "depth.png"):
            os.symlink(
                MINI / "redkitchen" / "seq-01" / f"frame-{i:06d}.{kind}",
                seq / f"frame-{i:06d}.{kind}",
            )
        pose = np.loadtxt(MINI / "redkitchen" / "seq-01" / f"frame-{i:06d}.pose.txt")
        pose[:3, :3] *= 1 - 2e-4
        np.savetxt(seq / f"frame-{i:06d}.pose.txt", pose)
    summary = prepare.prepare_dataset(
        tmp_path / "mini", tmp_path / "out", prepare.PrepareOptions(voxel=0.02, split_by_index=0.5)
    )
    assert summary.pairs == {"train": 1, "val": 0, "test": 1}
    assert main(["data", "check", str(tmp_path / "out")]) == 0
    assert "ok" in capsys.readouterr().out
    record = execute(
        RunSpec(
            "oracle",
            (),
            (),
            data=str(tmp_path / "out"),
            profile="smoke",
            seed=0,
            overrides=("oracle.noise_px=0.0", "oracle.outliers=0.0"),
        ),
        progress=False,
    )
    assert record.mean["pairs"] == 1 and record.mean["IR"] == 1.0 and record.mean["RR@0.05"] == 1.0


def test_factorize_keeps_the_order_of_first_appearance():
    """The voxel reduction's factorize (numpy, no pandas): the values pandas.factorize gives."""
    from mincd_bench.data.prepare import factorize

    inverse, unique = factorize(np.array([7, -3, 7, 12, -3, 5, 12, 7], dtype=np.int64))
    assert unique.tolist() == [7, -3, 12, 5]
    assert inverse.tolist() == [0, 1, 0, 2, 1, 3, 2, 0]
    inverse, unique = factorize(np.array([], dtype=np.int64))
    assert inverse.tolist() == [] and unique.tolist() == []


def test_a_worker_whose_prepare_is_gone_stops_before_its_next_fragment(tmp_path, monkeypatch):
    from mincd_bench.data import prepare as prep

    monkeypatch.setattr(
        prep, "_PARENT", 4242
    )  # started by pid 4242, which has gone: now a child of init
    monkeypatch.setattr(prep.os, "getppid", lambda: 1)
    with pytest.raises(SystemExit):
        prep._prepare_sequence(tmp_path, [(None, 0, 1, 0, "train")], prep.PrepareOptions(), 0.5)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(prep.os, "getppid", lambda: 4242)
    assert prep._orphaned() is False
    monkeypatch.setattr(
        prep, "_PARENT", None
    )  # the prepare's own process (workers=1): never orphaned
    assert prep._orphaned() is False
