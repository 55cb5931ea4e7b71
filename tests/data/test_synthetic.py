"""The synthetic renderer: layout, determinism, geometric consistency, sensor markers, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer

from mincd_bench.commands.synth import register
from mincd_bench.data import synthetic as synth
from mincd_bench.data.io import read_color, read_depth, read_intrinsics, read_pose
from mincd_bench.data.synthetic import catalogue, jobs
from mincd_bench.data.synthetic.render import render
from mincd_bench.data.synthetic.runtime import SceneRuntime
from mincd_bench.data.synthetic.styles import SEVEN_SCENES, STYLES, build_scene
from mincd_bench.data.synthetic.trajectory import trajectory
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, backproject, inverse_transform, project

SIZE = (120, 160)  # (H, W)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def chess(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("synth") / "synthetic-7scenes"
    summary = synth.synthesize(
        root,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    return root, summary


def test_layout_matches_7scenes_raw_release(chess):
    root, summary = chess
    assert (
        summary["frames"] == {"chess": 6}
        and summary["sequences"] == [2, 2, 2]
        and summary["rendered"] == 6
    )
    scene = root / "chess"
    assert (scene / "TrainSplit.txt").read_text() == "sequence1\nsequence2\n"
    assert (scene / "TestSplit.txt").read_text() == "sequence3\n"
    k = read_intrinsics(scene / "camera-intrinsics.txt")
    assert np.allclose(k, synth.intrinsics("7scenes", "chess", SIZE))
    for seq in ("seq-01", "seq-02", "seq-03"):
        names = sorted(p.name for p in (scene / seq).iterdir())
        assert names == [
            f"frame-{i:06d}.{kind}"
            for i in range(2)
            for kind in ("color.png", "depth.png", "pose.txt")
        ]
        pose = read_pose(scene / seq / "frame-000000.pose.txt")  # checks 4x4 and rigid
        color = read_color(scene / seq / "frame-000000.color.png")
        depth = read_depth(scene / seq / "frame-000000.depth.png")
        assert color.shape == (*SIZE, 3) and depth.shape == SIZE
        assert (depth > 0).mean() > 0.5 and depth.max() < 6.0
        assert np.all(pose[:3, 3] > 0) and np.all(pose[:3, 3] < STYLES["chess"].room[0][1] + 0.1)
        assert color.std() > 10  # not a flat image
    meta = json.loads((root / "dataset.json").read_text())
    assert meta["synthetic"] is True and meta["complete"] is True
    assert (
        meta["dataset"] == "synthetic-7scenes" and meta["seed"] == 3 and meta["styles"] == ["chess"]
    )
    assert meta["generator"] == synth.GENERATOR and meta["version"] == synth.VERSION
    assert meta["scenes"]["chess"]["depth_invalid"] == 65535 and meta["scenes"]["chess"][
        "test"
    ] == ["sequence3"]


def test_same_seed_same_bytes_other_seed_other_bytes(chess, tmp_path):
    root, _ = chess
    again = tmp_path / "again"
    jobs._RUNTIMES.clear()  # rebuild the scene from the seed, not from the cache
    synth.synthesize(
        again,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    assert _files(again) == _files(root)
    other = tmp_path / "other"
    synth.synthesize(
        other,
        scenes=["chess"],
        frames=2,
        sequences=1,
        seed=4,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    a, b = _files(other), _files(root)
    assert a["chess/seq-01/frame-000000.color.png"] != b["chess/seq-01/frame-000000.color.png"]


def test_resume_rewrites_only_missing_frames_identically(chess, tmp_path):
    root, _ = chess
    copy = tmp_path / "copy"
    synth.synthesize(
        copy,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    lost = copy / "chess" / "seq-02" / "frame-000001.color.png"
    lost.unlink()
    summary = synth.synthesize(
        copy,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    assert summary["rendered"] == 1 and summary["skipped"] == 5
    assert lost.read_bytes() == (root / "chess" / "seq-02" / "frame-000001.color.png").read_bytes()
    # fewer frames later: the surplus frames are removed, the rest kept
    summary = synth.synthesize(
        copy,
        scenes=["chess"],
        frames=3,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    assert summary["rendered"] == 0 and summary["sequences"] == [1, 1, 1]
    assert not (copy / "chess" / "seq-01" / "frame-000001.pose.txt").exists()
    with pytest.raises(InputError, match="seed"):
        synth.synthesize(
            copy, scenes=["chess"], frames=3, seed=5, progress=False, _image_size=SIZE, _workers=1
        )


def _pixels(h, w):
    v, u = np.mgrid[0:h, 0:w]
    return np.stack([u.ravel(), v.ravel()], 1).astype(np.float64)


def _reprojection(frame_a, frame_b, k, pose_b):
    """Back-projects A's depth to the world and into B: (depth of the points in B, B's depth there,
    A's colours, B's colours), for the points that land on valid pixels of B."""
    (color_a, depth_a, pose_a), (color_b, depth_b, _) = frame_a, frame_b
    h, w = depth_a.shape
    pix = _pixels(h, w)
    za = depth_a.ravel()
    keep = za > 0
    pts_a = backproject(pix[keep], za[keep], k)
    pts_b = apply_transform(apply_transform(pts_a, pose_a), inverse_transform(pose_b))
    uv, zb = project(pts_b, k)
    uvi = np.rint(uv).astype(int)
    inside = (zb > 0) & (uvi[:, 0] >= 0) & (uvi[:, 0] < w) & (uvi[:, 1] >= 0) & (uvi[:, 1] < h)
    measured = depth_b[uvi[inside, 1], uvi[inside, 0]]
    valid = measured > 0
    col_a = color_a.reshape(-1, 3)[keep][inside][valid].astype(float)
    col_b = color_b[uvi[inside, 1], uvi[inside, 0]][valid].astype(float)
    return zb[inside][valid], measured[valid], col_a, col_b


def test_depth_pose_and_intrinsics_are_consistent_across_views(chess):
    root, _ = chess
    seq = root / "chess" / "seq-01"
    k = read_intrinsics(root / "chess" / "camera-intrinsics.txt")
    frames = []
    for i in (0, 1):
        stem = seq / f"frame-{i:06d}"
        frames.append(
            (
                read_color(f"{stem}.color.png"),
                read_depth(f"{stem}.depth.png"),
                read_pose(f"{stem}.pose.txt"),
            )
        )
    predicted, measured, col_a, col_b = _reprojection(frames[0], frames[1], k, frames[1][2])
    err = np.abs(predicted - measured)
    assert len(err) > 0.5 * SIZE[0] * SIZE[1]
    assert np.median(err) < 0.01 and np.mean(err < 0.03) > 0.85
    # texture is a function of the surface point: the same point has about the same colour
    close = err < 0.02
    assert np.median(np.abs(col_a[close] - col_b[close]).mean(1)) < 12
    # a control the test can fail: 5 cm off in B's pose breaks the agreement
    shifted = frames[1][2].copy()
    shifted[:3, 3] += shifted[:3, 0] * 0.05
    predicted, measured, _, _ = _reprojection(frames[0], frames[1], k, shifted)
    assert np.mean(np.abs(predicted - measured) < 0.01) < 0.5


def test_invalid_depth_marker_per_style(chess, tmp_path):
    root, _ = chess
    raw = [
        np.asarray(__import__("cv2").imread(str(p), -1))
        for p in sorted((root / "chess").rglob("*.depth.png"))
    ]
    assert raw[0].dtype == np.uint16
    assert all((d == 65535).any() and not (d == 0).any() for d in raw)
    stand_in = tmp_path / "synthetic-realsense-like"
    summary = synth.synthesize(
        stand_in,
        dataset="realsense-like",
        scenes=["S2"],
        frames=2,
        seed=0,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    assert summary["sequences"] == [2]
    scene = stand_in / "S2"
    assert (scene / "TrainSplit.txt").read_text() == "" and (
        scene / "TestSplit.txt"
    ).read_text() == "sequence1\n"
    assert np.allclose(
        read_intrinsics(scene / "camera-intrinsics.txt"),
        synth.intrinsics("realsense-like", "S2", SIZE),
    )
    d = np.asarray(__import__("cv2").imread(str(scene / "seq-01" / "frame-000000.depth.png"), -1))
    assert (
        (d == 0).any() and not (d == 65535).any() and d.max() <= 4000
    )  # realsense-like: clipped at 4 m
    meta = json.loads((stand_in / "dataset.json").read_text())
    assert (
        meta["dataset"] == "synthetic-realsense-like" and meta["scenes"]["S2"]["depth_invalid"] == 0
    )


def test_intrinsics_of_every_dataset():
    assert np.allclose(
        synth.intrinsics("7scenes", "office"), [[585, 0, 320], [0, 585, 240], [0, 0, 1]]
    )
    assert np.allclose(
        synth.intrinsics("rgbdv2-like", "S1"), [[570.3, 0, 320], [0, 570.3, 240], [0, 0, 1]]
    )
    assert np.allclose(
        synth.intrinsics("scannet-like", "S7"), [[577.9, 0, 319.5], [0, 577.9, 239.5], [0, 0, 1]]
    )
    assert np.allclose(
        synth.intrinsics("realsense-like", "S3"), [[615, 0, 320], [0, 615, 240], [0, 0, 1]]
    )
    assert synth.sequence_sizes(100, 3) == [34, 33, 33] and min(synth.sequence_sizes(100, 3)) >= 25
    assert synth.splits("7scenes", 3) == ([1, 2], [3]) and synth.splits("scannet-like", 1) == (
        [],
        [1],
    )


@pytest.mark.parametrize("style", SEVEN_SCENES + ("rgbdv2-like",))
def test_camera_paths_are_smooth_and_inside_the_room(style):
    spec = build_scene(style, 0, "S1" if style.endswith("-like") else style, 0)
    traj = trajectory(spec, 0, 1)
    poses = np.array([traj.pose(i) for i in range(60)])
    rot = poses[:, :3, :3]
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-9) and np.allclose(
        np.linalg.det(rot), 1
    )
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    turns = np.degrees(
        np.arccos(np.clip((np.einsum("nij,nij->n", rot[1:], rot[:-1]) - 1) / 2, -1, 1))
    )
    assert steps.max() < 0.03 and turns.max() < 3.0 and steps.mean() > 0.005
    assert np.all(poses[:, :3, 3] > 0.2) and np.all(poses[:, :3, 3] < spec.room - 0.2)


def test_styles_differ():
    """Each style builds its own furniture in a room of its own size range (not just other random
    draws)."""
    specs = {s: build_scene(s, 0, s, 0) for s in ("chess", "office")}
    materials = {s: {p.material for p in spec.parts} for s, spec in specs.items()}
    assert {"board", "boardframe"} <= materials["chess"] and "board" not in materials["office"]
    assert {"desk", "keyboard"} <= materials["office"] and not {"desk", "keyboard"} & materials[
        "chess"
    ]
    for style, spec in specs.items():
        assert spec.style == style and set(spec.textures) == materials[style]
        assert all(
            lo <= x <= hi for x, (lo, hi) in zip(spec.room, STYLES[style].room, strict=False)
        )
    again = build_scene(
        "chess", 0, "chess", 0
    )  # deterministic: the differences come from the style
    assert np.array_equal(again.room, specs["chess"].room) and len(again.parts) == len(
        specs["chess"].parts
    )


def test_bad_arguments_name_the_argument(tmp_path):
    with pytest.raises(
        InputError,
        match="--dataset.*7scenes, rgbdv2-like, scannet-like, realsense-like, pretrain, all",
    ):
        synth.synthesize(tmp_path, dataset="nyu")
    with pytest.raises(
        InputError, match="--scenes.*chess, fire, heads, office, pumpkin, kitchen, stairs"
    ):
        synth.synthesize(tmp_path, scenes=["chess", "library"])
    with pytest.raises(InputError, match="--scenes.*S1"):
        synth.synthesize(tmp_path, dataset="scannet-like", scenes=["chess"])
    with pytest.raises(InputError, match="--frames"):
        synth.synthesize(tmp_path, frames=0)
    with pytest.raises(InputError, match="--sequences"):
        synth.synthesize(tmp_path, frames=2, sequences=3)
    with pytest.raises(InputError, match="--scenes"):
        synth.synthesize(tmp_path, dataset="all", scenes=["chess"])
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="afile"):
        synth.synthesize(tmp_path / "afile", frames=1, _image_size=SIZE)
    assert not any(tmp_path.rglob("dataset.json"))


def test_cli_command(tmp_path):
    app, data_app = typer.Typer(), typer.Typer()
    app.add_typer(data_app, name="data")
    register(app, data_app)
    with pytest.raises(InputError, match="--dataset"):
        app(
            args=["data", "synth", "--dataset", "tum", "--out", str(tmp_path)],
            standalone_mode=False,
        )
    with pytest.raises(InputError, match="--scenes.*valid|--scenes.*chess, fire"):
        app(
            args=["data", "synth", "--scenes", "chess,attic", "--out", str(tmp_path)],
            standalone_mode=False,
        )
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_two_worker_processes_write_the_same_bytes(chess, tmp_path):
    root, _ = chess
    par = tmp_path / "parallel"
    summary = synth.synthesize(
        par,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=2,
    )
    assert summary["rendered"] == 6 and _files(par) == _files(root)


def test_pretraining_rooms_are_no_evaluation_room():
    """No pretraining room shares its build key (seed, style, scene index) with a room of an
    evaluation dataset, and what they render differs."""
    from mincd_bench.data.standins import SYNTHETIC

    evaluation = set()
    for default in SYNTHETIC.values():
        if default.dataset == catalogue.PRETRAIN:
            continue
        for scene in synth.scene_names(default.dataset):
            evaluation.add((default.seed, *synth.scene_style(default.dataset, scene)))
    seed = SYNTHETIC["synthetic-pretrain"].seed
    pretraining = {
        (seed, *synth.scene_style(catalogue.PRETRAIN, s)) for s in catalogue.PRETRAIN_SCENES
    }
    assert (
        len(pretraining) == len(catalogue.PRETRAIN_SCENES) == 900 and not pretraining & evaluation
    )
    assert {style for _, style, _ in pretraining} == {
        style for _, style, _ in evaluation
    }  # every style
    # held-out rooms: r4 of each style (the last one while there were 5 rooms a style, so the
    # trunk's validation set stayed when the set grew), all their sequences in the test split
    assert [s for s in catalogue.PRETRAIN_SCENES if catalogue.is_pretrain_validation(s)] == [
        f"{style}-r4" for style in catalogue.PRETRAIN_STYLES
    ]
    assert synth.splits(catalogue.PRETRAIN, 2, "office-r4") == ([], [1, 2])
    assert synth.splits(catalogue.PRETRAIN, 2, "office-r0") == ([1, 2], [])
    assert synth.splits(catalogue.PRETRAIN, 2, "office-r14") == ([1, 2], [])
    assert synth.splits(catalogue.PRETRAIN, 2, "office-r59") == ([1, 2], [])
    assert synth.splits(catalogue.PRETRAIN, 2, "office-r74") == ([1, 2], [])
    assert synth.splits(catalogue.PRETRAIN, 2, "office-r89") == ([1, 2], [])
    # the rooms differ: sizes of the room box, and the first rendered frame
    for style in ("office", "scannet-like"):
        room = build_scene(style, 0, style, 0)  # office / S1 of the stand-in
        others = [
            build_scene(style, seed, f"{style}-r{k}", catalogue.PRETRAIN_INDEX_BASE + k)
            for k in range(5)
        ]
        assert all(not np.allclose(o.room, room.room) for o in others)
        size = (48, 64)
        frames = []
        for spec, s in [(room, 0), (others[0], seed)]:
            rt = SceneRuntime(spec, size, synth.intrinsics("7scenes", "office", size))
            rgb, _ = render(rt, trajectory(spec, s, 1).pose(0), np.random.default_rng(0))
            frames.append(rgb)
        assert not np.array_equal(frames[0], frames[1])


def test_pretrain_rooms_selects_a_block_of_every_style_without_the_held_out_room():
    assert catalogue.pretrain_rooms(None) == range(90)
    assert catalogue.pretrain_rooms("30-44") == range(30, 45) and catalogue.pretrain_rooms(
        7
    ) == range(7, 8)
    assert catalogue.pretrain_rooms("60-74") == range(60, 75) and catalogue.pretrain_rooms(
        "75-89"
    ) == range(75, 90)
    block = catalogue.pretrain_train_scenes(catalogue.pretrain_rooms("3-5"))
    assert block == tuple(f"{style}-r{k}" for style in catalogue.PRETRAIN_STYLES for k in (3, 5))
    assert catalogue.pretrain_validation_scenes() == tuple(
        f"{s}-r4" for s in catalogue.PRETRAIN_STYLES
    )
    for bad in ("5-3", "0-90", "a-b", "30-", True, -1):
        with pytest.raises(InputError, match=r"pretrain.rooms.*0 <= A <= B <= 89"):
            catalogue.pretrain_rooms(bad)


def test_single_threaded_builds_scenes_on_one_thread(monkeypatch):
    """What a render worker does first and ``benchmarks/first_use.py`` calls to time one core:
    scenes built afterwards get one open3d thread (before: the process's default, 0 = all), OpenCV
    one."""
    import cv2

    built = []

    class Runtime:
        def __init__(self, spec, image_size, k, threads):
            built.append(threads)

    monkeypatch.setattr(jobs, "SceneRuntime", Runtime)
    monkeypatch.setattr(jobs, "_RUNTIMES", type(jobs._RUNTIMES)())
    monkeypatch.setattr(jobs, "_THREADS", 0)
    before = cv2.getNumThreads()
    jobs.scene_runtime("7scenes", "office", 0, (48, 64))
    try:
        jobs.single_threaded()
        jobs.scene_runtime("7scenes", "chess", 0, (48, 64))
        assert (built, cv2.getNumThreads()) == ([0, 1], 1)
    finally:
        cv2.setNumThreads(before)


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def test_normal_maps_are_exact_camera_frame_normals_and_leave_the_images_alone(chess, tmp_path):
    from mincd_bench.data.normals import (
        check_normal_map,
        depth_normals,
        normal_map_path,
        read_normal_map,
    )

    root, _ = chess
    later = tmp_path / "later"  # rendered first without, then given normal maps alone
    synth.synthesize(
        later,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        _image_size=SIZE,
        _workers=1,
    )
    summary = synth.synthesize(
        later,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        normals=True,
        _image_size=SIZE,
        _workers=1,
    )
    assert summary["rendered"] == 0
    at_once = tmp_path / "at_once"
    synth.synthesize(
        at_once,
        scenes=["chess"],
        frames=6,
        sequences=3,
        seed=3,
        progress=False,
        normals=True,
        _image_size=SIZE,
        _workers=1,
    )
    files, later_files = _files(at_once), _files(later)
    maps = sorted(k for k in files if k.endswith(".normal.png"))
    assert len(maps) == 6 and later_files == files
    assert {k: v for k, v in files.items() if not k.endswith(".normal.png")} == _files(root)
    k = read_intrinsics(at_once / "chess" / "camera-intrinsics.txt")
    color = at_once / "chess" / "seq-01" / "frame-000000.color.png"
    normals = read_normal_map(normal_map_path(color))
    stats = check_normal_map(normals, SIZE, k, color)
    assert stats["pixels"] == SIZE[0] * SIZE[1]  # a closed room: every ray hits a surface
    # the same normals as the cross product of the back-projected exact (noise-free) depth, to the
    # 16-bit quantisation, wherever a pixel and its 4 neighbours lie on one surface
    from mincd_bench.data.synthetic.render import cast

    rt, _ = jobs.scene_runtime("7scenes", "chess", 3, SIZE)
    exact_depth = cast(rt, read_pose(color.with_name("frame-000000.pose.txt"))).z.reshape(SIZE)
    from_depth = depth_normals(exact_depth, k)
    both = np.linalg.norm(from_depth, axis=-1) > 0
    angles = _angles_deg(normals[both], from_depth[both])
    assert (
        both.sum() > 0.9 * SIZE[0] * SIZE[1]
        and np.median(angles) < 0.01
        and np.mean(angles < 1.0) > 0.85
    )
    # a control the check can fail: the same map turned away from the camera
    with pytest.raises(InputError, match="facing"):
        check_normal_map(-normals, SIZE, k, color)
    # prepared, data.image_normals=rendered reads them as the image's normal channels
    from mincd_bench.config import load_config
    from mincd_bench.data import prepare
    from mincd_bench.data.normals import resize_normals
    from mincd_bench.data.pairs import PairDataset
    from mincd_bench.data.prepared import load_pairs

    prepare.prepare_dataset(
        at_once, tmp_path / "prepared", prepare.PrepareOptions(fragment_frames=1, voxel=0.0)
    )
    pairs = load_pairs(tmp_path / "prepared", "test")
    assert [p.image_normal_file.name for p in pairs] == [
        "frame-000000.normal.png",
        "frame-000001.normal.png",
    ]
    cfg = load_config("smoke", ["data.image_normals=rendered"]).data
    sample = PairDataset(pairs, cfg, inputs="paper")[0]
    want = resize_normals(read_normal_map(pairs[0].image_normal_file), tuple(cfg.image_size))
    np.testing.assert_array_equal(sample.image[3:].numpy(), want.transpose(2, 0, 1))
