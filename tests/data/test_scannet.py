"""ScanNet (SensReader export) reader and colour registration, on tiny fixtures built here."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from mincd_bench.data import scannet
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import scale_intrinsics
from tests.data.rgbd_scene import render_color, render_depth, trajectory, write_depth, write_matrix

# a 1/10-scale ScanNet: depth 64x48, colour 130x97 with its own (off-centre) principal point
K_DEPTH = np.array([[57.76, 0, 31.89], [0, 57.87, 24.27], [0, 0, 1.0]])
K_COLOR = np.array([[116.96, 0, 64.63], [0, 116.71, 48.99], [0, 0, 1.0]])
DEPTH_HW, COLOR_HW = (48, 64), (97, 130)


def _k4(k: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = k
    return out


def cameras(scale: int = 1):
    """(K_depth, K_color, depth (H, W), colour (H, W)) of the fixture, ``scale`` times the 1/10
    size."""
    return (
        scale_intrinsics(K_DEPTH, scale, scale),
        scale_intrinsics(K_COLOR, scale, scale),
        (DEPTH_HW[0] * scale, DEPTH_HW[1] * scale),
        (COLOR_HW[0] * scale, COLOR_HW[1] * scale),
    )


def make_scene(
    root: Path,
    name: str = "scene0000_00",
    n: int = 12,
    invalid: tuple[int, ...] = (3, 7),
    seed: int = 0,
    scale: int = 1,
) -> tuple[Path, list[np.ndarray]]:
    scene = root / name
    k_depth, k_color, depth_hw, color_hw = cameras(scale)
    poses = trajectory(n, seed=seed)
    for i, pose in enumerate(poses):
        write_depth(scene / "depth" / f"{i}.png", render_depth(pose, k_depth, depth_hw))
        color = cv2.cvtColor(render_color(pose, k_color, color_hw), cv2.COLOR_RGB2BGR)
        (scene / "color").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(scene / "color" / f"{i}.jpg"), color, [cv2.IMWRITE_JPEG_QUALITY, 95])
        write_matrix(
            scene / "pose" / f"{i}.txt", np.full((4, 4), -np.inf) if i in invalid else pose
        )
    write_matrix(scene / "intrinsic/intrinsic_depth.txt", _k4(k_depth))
    write_matrix(scene / "intrinsic/intrinsic_color.txt", _k4(k_color))
    return scene, poses


def _read(root, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sequences = scannet.read_scannet(root, **kw)
    return sequences, [
        w.message for w in caught if isinstance(w.message, scannet.InvalidPoseWarning)
    ]


def test_reads_numeric_order_skips_invalid_poses(tmp_path):
    _, poses = make_scene(tmp_path)
    assert scannet.detect(tmp_path) and scannet.detect(tmp_path / "scene0000_00")
    (seq,), reported = _read(tmp_path)
    assert (seq.dataset, seq.scene, seq.name, seq.split) == (
        "scannet",
        "scene0000_00",
        "scene0000_00",
        "test",
    )
    expected = [i for i in range(12) if i not in (3, 7)]
    assert [f.frame_id for f in seq.frames] == [str(i) for i in expected]  # 10, 11 after 9
    for frame, i in zip(seq.frames, expected, strict=False):
        np.testing.assert_allclose(frame.camera_to_world, poses[i], atol=1e-8)
        np.testing.assert_allclose(frame.intrinsics, K_DEPTH)
        np.testing.assert_allclose(frame.color_intrinsics, K_COLOR)
        assert frame.color_file.name == f"{i}.jpg" and frame.depth_file.name == f"{i}.png"
        assert frame.depth_invalid == (0,) and frame.depth_scale == 1000.0
    assert len(reported) == 1
    assert (reported[0].scene, reported[0].skipped, reported[0].total) == ("scene0000_00", 2, 12)
    assert "skipped 2 of 12" in str(reported[0])


def test_scene_folder_as_root_and_no_warning_without_invalid(tmp_path):
    scene, _ = make_scene(tmp_path, n=3, invalid=())
    (seq,), reported = _read(scene)
    assert seq.scene == "scene0000_00" and len(seq.frames) == 3 and reported == []


def test_split_file_scenes_and_split_label(tmp_path):
    for i, name in enumerate(["scene0000_00", "scene0001_00", "scene0707_00"]):
        make_scene(tmp_path, name, n=2, invalid=(), seed=i)
    split_file = tmp_path / "scannetv2_test.txt"
    split_file.write_text("scene0707_00\nscene0000_00\n")
    seqs, _ = _read(tmp_path, split_file=split_file)
    assert [s.scene for s in seqs] == ["scene0707_00", "scene0000_00"]
    seqs, _ = _read(tmp_path, scenes=["scene0001_00"], split="val")
    assert [(s.scene, s.split) for s in seqs] == [("scene0001_00", "val")]
    seqs, _ = _read(tmp_path, scenes=["scene0000_00"], split_file=split_file)
    assert [s.scene for s in seqs] == ["scene0000_00"]
    assert len(_read(tmp_path)[0]) == 3


def test_all_invalid_scene_is_left_out_with_its_warning(tmp_path):
    make_scene(tmp_path, "scene0000_00", n=2, invalid=(0, 1))
    make_scene(tmp_path, "scene0001_00", n=2, invalid=())
    seqs, reported = _read(tmp_path)
    assert [s.scene for s in seqs] == ["scene0001_00"]
    assert [(w.scene, w.skipped) for w in reported] == [("scene0000_00", 2)]


def _interior_error(image, reference, margin=4):
    inner = (slice(margin, -margin), slice(margin, -margin))
    valid = reference[inner].sum(-1) > 0
    return np.abs(image[inner].astype(float) - reference[inner].astype(float))[valid].mean()


@pytest.mark.parametrize(
    "k_color, k_depth, color_hw, depth_hw",
    [
        (K_COLOR, K_DEPTH, COLOR_HW, DEPTH_HW),
        # full-size ScanNet-like calibration: 1296x968 colour with a wider view than the 640x480
        # depth
        (
            np.array([[1170.19, 0, 647.75], [0, 1170.19, 483.75], [0, 0, 1]]),
            np.array([[571.62, 0, 319.5], [0, 571.62, 239.5], [0, 0, 1]]),
            (968, 1296),
            (480, 640),
        ),
    ],
)
def test_register_color_to_depth_matches_direct_rendering(k_color, k_depth, color_hw, depth_hw):
    pose = trajectory(2)[1]
    color = render_color(pose, k_color, color_hw)
    reference = render_color(pose, k_depth, depth_hw)
    registered = scannet.register_color_to_depth(color, k_color, k_depth, depth_hw)
    assert registered.shape == (*depth_hw, 3) and registered.dtype == np.uint8
    naive = cv2.resize(color, depth_hw[::-1], interpolation=cv2.INTER_AREA)
    err, err_naive = _interior_error(registered, reference), _interior_error(naive, reference)
    assert err < 2.5, err
    assert err < 0.5 * err_naive, (err, err_naive)
    gray = scannet.register_color_to_depth(
        cv2.cvtColor(color, cv2.COLOR_RGB2GRAY), k_color, k_depth, depth_hw
    )
    assert gray.shape == depth_hw


def test_register_identity_is_exact():
    color = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    out = scannet.register_color_to_depth(color, K_DEPTH, K_DEPTH, (48, 64))
    np.testing.assert_array_equal(out, color)


# ---- bad input ---------------------------------------------------------------------------------


def _raises(root, match, **kw):
    with pytest.raises(InputError, match=match) as info:
        _read(root, **kw)
    assert "\n" not in str(info.value)
    return info.value


@pytest.fixture()
def scene(tmp_path):
    return make_scene(tmp_path, n=3, invalid=())[0]


def test_missing_root_and_no_scenes(tmp_path):
    _raises(tmp_path / "nowhere", "exported ScanNet scenes")
    (tmp_path / "empty").mkdir()
    _raises(tmp_path / "empty", "scene folders scene")


def test_missing_depth_for_colour(scene):
    (scene / "depth/1.png").unlink()
    assert _raises(scene, "depth PNG of 1.jpg").where == str(scene / "depth/1.png")


def test_missing_pose_file(scene):
    (scene / "pose/2.txt").unlink()
    assert _raises(scene, "4x4 camera-to-world pose").where == str(scene / "pose/2.txt")


def test_bad_pose_not_4x4_or_not_rigid(scene):
    (scene / "pose/1.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    assert _raises(scene, "16 numbers").where == str(scene / "pose/1.txt")
    (scene / "pose/1.txt").write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    assert _raises(scene, "rigid").where == str(scene / "pose/1.txt")


def test_bad_intrinsics(scene):
    shutil.copy(scene / "intrinsic/intrinsic_color.txt", scene / "intrinsic/intrinsic_depth.txt")
    err = _raises(scene, "principal point inside")  # colour K given for the depth image
    assert err.where.endswith("intrinsic_depth.txt")
    np.savetxt(scene / "intrinsic/intrinsic_depth.txt", K_DEPTH)
    _raises(scene, "16 numbers")
    (scene / "intrinsic/intrinsic_color.txt").unlink()
    write_matrix(scene / "intrinsic/intrinsic_depth.txt", _k4(K_DEPTH))
    assert _raises(scene, "4x4 intrinsics").where.endswith("intrinsic_color.txt")


def test_unknown_scene_and_bad_split(tmp_path, scene):
    assert "scene0999_00" in _raises(tmp_path, "unknown scene", scenes=["scene0999_00"]).expected
    split_file = tmp_path / "split.txt"
    split_file.write_text("scene0999_00\n")
    assert _raises(tmp_path, "unknown scene", split_file=split_file).where == str(split_file)
    _raises(tmp_path, "split file", split_file=tmp_path / "absent.txt")
    _raises(tmp_path, "train, val, test", split="all")


def test_unreadable_depth(scene):
    (scene / "depth/0.png").write_bytes(b"\x89PNG broken")
    _raises(scene, "not a readable image")


def test_end_to_end_prepare_registers_colour(tmp_path):
    """Export fixture -> data prepare -> pairs: GT residual small, image registered to the depth
    camera."""
    from mincd_bench.data.io import read_color
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import load_pairs
    from tests.data.rgbd_scene import gt_alignment_residual

    _, poses = make_scene(tmp_path / "src", scale=4)  # depth 256x192, colour 520x388
    k_depth, _, depth_hw, _ = cameras(4)
    with pytest.warns(scannet.InvalidPoseWarning, match="skipped 2 of 12"):
        prepare_dataset(tmp_path / "src", tmp_path / "out", PrepareOptions(fragment_frames=5))
    pairs = load_pairs(tmp_path / "out", "test")
    assert [p.frame_ids for p in pairs] == [("0", "1", "2", "4", "5"), ("6", "8", "9", "10", "11")]
    for pair in pairs:
        assert pair.dataset == "scannet" and pair.overlap > 0.8
        np.testing.assert_allclose(pair.intrinsics, k_depth)
        assert gt_alignment_residual(pair) < 0.008  # measured ~0.004 m at this resolution
        image = read_color(pair.image_file)
        assert image.shape[:2] == depth_hw
        reference = render_color(poses[int(pair.frame_ids[2])], k_depth, depth_hw)
        assert _interior_error(image, reference) < 3.0  # JPEG + resampling, 0..255 scale
