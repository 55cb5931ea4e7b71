"""Self-collected RGB-D folder reader (docs/self-collected-layout.md) on tiny fixtures built
here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mincd_bench.data import rgbd_folder
from mincd_bench.data.io import read_depth
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import scale_intrinsics
from tests.data.rgbd_scene import (
    render_color,
    render_depth,
    trajectory,
    write_color,
    write_depth,
    write_matrix,
)

K = np.array(
    [[61.5, 0, 31.7], [0, 61.5, 24.2], [0, 0, 1.0]]
)  # a RealSense-like 615 px at 1/10 scale
HW = (48, 64)
NAMES = ["f2", "f10", "f1"]  # natural order: f1, f2, f10


def make_folder(
    scene: Path,
    posed: bool = True,
    scale: float = 4000.0,
    k_line: bool = True,
    seed: int = 0,
    size: int = 1,
) -> dict[str, np.ndarray]:
    """Frames NAMES of the fixture camera, ``size`` times 64x48; depth in 1/``scale`` m."""
    k, hw = scale_intrinsics(K, size, size), (HW[0] * size, HW[1] * size)
    poses = dict(zip(NAMES, trajectory(len(NAMES), seed=seed), strict=False))
    for name, pose in poses.items():
        write_depth(scene / "depth" / f"{name}.png", render_depth(pose, k, hw), scale=scale)
        write_color(scene / "color" / f"{name}.png", render_color(pose, k, hw))
        if posed:
            write_matrix(scene / "poses" / f"{name}.txt", pose)
    if k_line:
        (scene / "intrinsics.txt").write_text(f"{k[0, 0]} {k[1, 1]} {k[0, 2]} {k[1, 2]}\n")
    return poses


def test_posed_scene(tmp_path):
    poses = make_folder(tmp_path)
    (tmp_path / "config.yaml").write_text("depth_scale: 4000\ndataset: my-realsense\n")
    assert rgbd_folder.detect(tmp_path)
    (seq,) = rgbd_folder.read_rgbd_folder(tmp_path)
    assert (seq.dataset, seq.scene, seq.name, seq.split) == (
        "my-realsense",
        tmp_path.name,
        tmp_path.name,
        "test",
    )
    assert [f.frame_id for f in seq.frames] == ["f1", "f2", "f10"]
    for frame in seq.frames:
        np.testing.assert_allclose(frame.camera_to_world, poses[frame.frame_id], atol=1e-8)
        np.testing.assert_allclose(frame.intrinsics, K)
        assert (frame.depth_scale, frame.depth_invalid, frame.max_depth) == (4000.0, (0,), 6.0)
        assert frame.color_intrinsics is None
        depth = read_depth(frame.depth_file, scale=frame.depth_scale, invalid=frame.depth_invalid)
        expected = render_depth(poses[frame.frame_id], K, HW)
        np.testing.assert_allclose(depth, expected, atol=0.5 / 4000 + 1e-6)


def test_options_override_config_and_3x3_intrinsics(tmp_path):
    make_folder(tmp_path, scale=1000.0, k_line=False)
    np.savetxt(tmp_path / "intrinsics.txt", K)
    (tmp_path / "config.yaml").write_text("depth_scale: 4000\nmax_depth: 3.5\nsplit: val\n")
    (seq,) = rgbd_folder.read_rgbd_folder(tmp_path, depth_scale=1000, split="train")
    frame = seq.frames[0]
    assert (frame.depth_scale, frame.max_depth, seq.split) == (1000.0, 3.5, "train")
    np.testing.assert_allclose(frame.intrinsics, K)


def test_without_poses_every_frame_is_its_own_sequence(tmp_path):
    make_folder(tmp_path, posed=False)
    assert rgbd_folder.detect(tmp_path)
    seqs = rgbd_folder.read_rgbd_folder(tmp_path)
    assert [(s.scene, s.name, len(s.frames)) for s in seqs] == [
        (tmp_path.name, n, 1) for n in ("f1", "f2", "f10")
    ]
    for seq in seqs:
        np.testing.assert_array_equal(seq.frames[0].camera_to_world, np.eye(4))
        assert seq.frames[0].depth_scale == 1000.0  # default: millimetres


def test_scene_subfolders_share_or_override_settings(tmp_path):
    make_folder(tmp_path / "lab", k_line=False, seed=1)
    make_folder(tmp_path / "office", seed=2)  # its own intrinsics.txt
    k_root = K.copy()
    k_root[0, 0] = k_root[1, 1] = 60.0
    np.savetxt(tmp_path / "intrinsics.txt", k_root)
    (tmp_path / "config.yaml").write_text("depth_scale: 4000\n")
    (tmp_path / "office" / "config.yaml").write_text("dataset: office-cam\n")
    seqs = rgbd_folder.read_rgbd_folder(tmp_path)
    assert [(s.dataset, s.scene) for s in seqs] == [
        ("self-collected", "lab"),
        ("office-cam", "office"),
    ]
    np.testing.assert_allclose(seqs[0].frames[0].intrinsics, k_root)
    np.testing.assert_allclose(seqs[1].frames[0].intrinsics, K)
    assert {f.depth_scale for s in seqs for f in s.frames} == {4000.0}
    assert [s.scene for s in rgbd_folder.read_rgbd_folder(tmp_path, scenes=["office"])] == [
        "office"
    ]


def test_unregistered_colour_with_colour_intrinsics(tmp_path):
    make_folder(tmp_path)
    k_color = np.array([[123.0, 0, 64.1], [0, 123.0, 47.8], [0, 0, 1]])
    for name in NAMES:  # a wider, bigger colour camera
        write_color(tmp_path / "color" / f"{name}.png", np.zeros((96, 128, 3), np.uint8))
    with pytest.raises(InputError, match="same size 64x48.*found 128x96"):
        rgbd_folder.read_rgbd_folder(tmp_path)
    np.savetxt(tmp_path / "intrinsics_color.txt", k_color)
    (seq,) = rgbd_folder.read_rgbd_folder(tmp_path)
    np.testing.assert_allclose(seq.frames[0].color_intrinsics, k_color)


# ---- bad input ---------------------------------------------------------------------------------


def _raises(root, match, **kw):
    with pytest.raises(InputError, match=match) as info:
        rgbd_folder.read_rgbd_folder(root, **kw)
    assert "\n" not in str(info.value)
    return info.value


@pytest.fixture()
def folder(tmp_path):
    make_folder(tmp_path / "cap")
    return tmp_path / "cap"


def test_missing_folders(tmp_path, folder):
    assert "self-collected-layout.md" in _raises(tmp_path / "nowhere", "RGB-D folder").expected
    (tmp_path / "empty").mkdir()
    _raises(tmp_path / "empty", "color/ and depth/")
    import shutil

    shutil.rmtree(folder / "depth")
    assert _raises(folder, "depth folder").where == str(folder / "depth")


def test_missing_depth_or_pose_for_colour(folder):
    (folder / "depth/f2.png").unlink()
    assert _raises(folder, "depth PNG of f2.png").where == str(folder / "depth/f2.png")
    write_depth(folder / "depth/f2.png", np.ones(HW))
    (folder / "poses/f10.txt").unlink()
    assert _raises(folder, "pose of f10.png").where == str(folder / "poses/f10.txt")


def test_bad_pose(folder):
    (folder / "poses/f1.txt").write_text("1 0 0\n0 1 0\n0 0 1\n")
    assert _raises(folder, "4x4").where == str(folder / "poses/f1.txt")
    (folder / "poses/f1.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 -1 0\n0 0 0 1\n")  # a reflection
    _raises(folder, "rigid")


def test_depth_colour_size_mismatch(folder):
    write_depth(folder / "depth/f1.png", np.ones((24, 32)))
    _raises(folder, "same size 32x24.*found 64x48")


def test_bad_depth_png(folder):
    write_color(
        folder / "depth/f1.png", np.zeros((*HW, 3), np.uint8)
    )  # 8-bit colour, not 16-bit depth
    _raises(folder, "16-bit single-channel depth PNG")


@pytest.mark.parametrize(
    "text, match",
    [
        ("1 2 3 4 5", "9 numbers.*found 5"),
        ("a b c d", "non-numeric"),
        ("0 61.5 31.7 24.2", "fx, fy > 0"),
        ("61.5 61.5 310 24.2", "principal point"),
    ],
)
def test_bad_intrinsics(folder, text, match):
    (folder / "intrinsics.txt").write_text(text)
    assert _raises(folder, match).where == str(folder / "intrinsics.txt")


def test_missing_intrinsics(folder):
    (folder / "intrinsics.txt").unlink()
    assert _raises(folder, "intrinsics").where == str(folder / "intrinsics.txt")


@pytest.mark.parametrize(
    "text, match",
    [
        ("depth_scal: 1000\n", "only the keys"),
        ("depth_scale: -1\n", "positive"),
        ("depth_invalid: [70000]\n", "0..65535"),
        ("split: all\n", "split one of"),
        ("[1, 2]\n", "YAML mapping"),
        ("a: [\n", "invalid YAML"),
    ],
)
def test_bad_config(folder, text, match):
    (folder / "config.yaml").write_text(text)
    assert _raises(folder, match).where == str(folder / "config.yaml")


def test_unknown_scene_and_duplicate_names(tmp_path, folder):
    assert _raises(tmp_path, "scenes present", scenes=["kitchen"]).where == str(
        tmp_path / "kitchen"
    )
    write_color(folder / "color/f1.jpg", np.zeros((*HW, 3), np.uint8))
    _raises(folder, "one colour file per name")


def test_detect_rejects_other_layouts(tmp_path):
    assert not rgbd_folder.detect(tmp_path)
    (tmp_path / "color").mkdir()
    (tmp_path / "depth").mkdir()
    assert not rgbd_folder.detect(tmp_path)  # no intrinsics.txt


def test_end_to_end_prepare_posed(tmp_path):
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import load_pairs
    from tests.data.rgbd_scene import gt_alignment_residual

    make_folder(tmp_path / "src", size=4)
    (tmp_path / "src" / "config.yaml").write_text("depth_scale: 4000\n")
    prepare_dataset(tmp_path / "src", tmp_path / "out", PrepareOptions(fragment_frames=3))
    (pair,) = load_pairs(tmp_path / "out", "test")
    assert (
        pair.frame_ids == ("f1", "f2", "f10")
        and pair.dataset == "self-collected"
        and pair.overlap > 0.85
    )
    assert gt_alignment_residual(pair) < 0.008  # measured ~0.003 m


def test_end_to_end_prepare_without_poses_gives_single_frame_pairs(tmp_path):
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import load_pairs
    from tests.data.rgbd_scene import gt_alignment_residual

    make_folder(tmp_path / "src", posed=False)
    summary = prepare_dataset(
        tmp_path / "src", tmp_path / "out", PrepareOptions()
    )  # default 25-frame fragments
    assert summary.provenance.format == "rgbd-folder"
    pairs = load_pairs(tmp_path / "out", "test")
    assert sorted(p.frame_ids for p in pairs) == [("f1",), ("f10",), ("f2",)]
    for pair in pairs:
        np.testing.assert_allclose(pair.cloud_to_camera, np.eye(4), atol=1e-12)
        assert pair.overlap == 1.0 and gt_alignment_residual(pair) < 1e-6
