"""RGB-D Scenes V2 reader on tiny fixtures in the release layout, built here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mincd_bench.data import rgbdv2
from mincd_bench.errors import InputError
from tests.data.rgbd_scene import (
    render_color,
    render_depth,
    rotation_to_quaternion,
    trajectory,
    write_color,
    write_depth,
)

K = rgbdv2.INTRINSICS
SIZE = (480, 640)


def make_release(
    base: Path, scenes: dict[int, int], rendered: bool = True, xyzw: bool = False
) -> tuple[Path, dict]:
    """``base/rgbd-scenes-v2`` with ``scenes = {number: n_frames}``; returns (root, {number:
    poses})."""
    root = base / "rgbd-scenes-v2"
    all_poses = {}
    for number, n in scenes.items():
        poses = trajectory(n, seed=number)
        all_poses[number] = poses
        img_dir = root / "imgs" / f"scene_{number:02d}"
        lines = []
        for i, pose in enumerate(poses):
            if rendered:
                depth, color = render_depth(pose, K, SIZE), render_color(pose, K, SIZE)
            else:  # constant frames: fast, for split tests
                depth, color = np.full(SIZE, 1.5), np.full((*SIZE, 3), 100, np.uint8)
            write_depth(img_dir / f"{i:05d}-depth.png", depth)
            write_color(img_dir / f"{i:05d}-color.png", color)
            q = rotation_to_quaternion(pose[:3, :3])
            q = q[[1, 2, 3, 0]] if xyzw else q
            lines.append(" ".join(f"{v:.9f}" for v in [*q, *pose[:3, 3]]))
        (root / "pc").mkdir(parents=True, exist_ok=True)
        (root / "pc" / f"{number:02d}.pose").write_text("\n".join(lines) + "\n")
    return root, all_poses


def test_quaternion_to_rotation_matches_scipy():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    expected = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # scipy: x y z w
    np.testing.assert_allclose(rgbdv2.quaternion_to_rotation(q), expected, atol=1e-12)


def test_reads_frames_poses_intrinsics(tmp_path):
    root, poses = make_release(tmp_path, {11: 3})
    assert rgbdv2.detect(root) and rgbdv2.detect(tmp_path)  # release folder or its parent
    (seq,) = rgbdv2.read_rgbdv2(tmp_path)
    assert (seq.dataset, seq.scene, seq.name, seq.split) == (
        "rgbdv2",
        "scene_11",
        "scene_11",
        "test",
    )
    assert [f.frame_id for f in seq.frames] == ["00000", "00001", "00002"]
    for frame, pose in zip(seq.frames, poses[11], strict=False):
        np.testing.assert_allclose(frame.camera_to_world, pose, atol=1e-7)
        np.testing.assert_array_equal(
            frame.intrinsics, [[570.3, 0, 320], [0, 570.3, 240], [0, 0, 1]]
        )
        assert frame.color_file.name == f"{frame.frame_id}-color.png"
        assert frame.depth_file.name == f"{frame.frame_id}-depth.png"
        assert (frame.depth_scale, frame.depth_invalid, frame.color_intrinsics) == (
            1000.0,
            (0,),
            None,
        )
    assert rgbdv2.default_overlap == 0.3


def test_camera_to_world_fuses_consistently(tmp_path):
    """Frame 1's depth, taken to the world and into frame 0's camera, agrees with frame 0's
    depth."""
    from mincd_bench.data.io import read_depth
    from mincd_bench.geometry.camera import (
        apply_transform,
        depth_to_points,
        inverse_transform,
        project,
    )

    make_release(tmp_path, {3: 2})
    f0, f1 = rgbdv2.read_rgbdv2(tmp_path)[0].frames
    points, _ = depth_to_points(read_depth(f1.depth_file, invalid=f1.depth_invalid), f1.intrinsics)
    in_cam0 = apply_transform(points, inverse_transform(f0.camera_to_world) @ f1.camera_to_world)
    pix, z = project(in_cam0, f0.intrinsics)
    u, v = np.round(pix).astype(int).T
    ok = (u >= 0) & (u < 640) & (v >= 0) & (v < 480) & (z > 0)
    depth0 = read_depth(f0.depth_file, invalid=f0.depth_invalid)
    assert ok.mean() > 0.8
    assert np.median(np.abs(depth0[v[ok], u[ok]] - z[ok])) < 0.005


def test_matr_split_and_all_test(tmp_path):
    make_release(tmp_path, {n: 1 for n in range(1, 15)}, rendered=False)
    splits = {s.scene: s.split for s in rgbdv2.read_rgbdv2(tmp_path)}
    assert [k for k, v in splits.items() if v == "train"] == [f"scene_{n:02d}" for n in range(1, 9)]
    assert [k for k, v in splits.items() if v == "val"] == ["scene_09", "scene_10"]
    assert [k for k, v in splits.items() if v == "test"] == [
        f"scene_{n:02d}" for n in range(11, 15)
    ]
    assert {s.split for s in rgbdv2.read_rgbdv2(tmp_path, split="all-test")} == {"test"}
    picked = rgbdv2.read_rgbdv2(tmp_path, scenes=["scene_12", 1, "9"])
    assert [(s.scene, s.split) for s in picked] == [
        ("scene_12", "test"),
        ("scene_01", "train"),
        ("scene_09", "val"),
    ]


def test_xyzw_switch(tmp_path):
    _, poses = make_release(tmp_path, {5: 2}, rendered=False, xyzw=True)
    (seq,) = rgbdv2.read_rgbdv2(tmp_path, quaternion="xyzw")
    np.testing.assert_allclose(seq.frames[1].camera_to_world, poses[5][1], atol=1e-7)
    # read with the wrong order the rotation differs: the switch is not a no-op
    (wrong,) = rgbdv2.read_rgbdv2(tmp_path)
    assert np.abs(wrong.frames[1].camera_to_world[:3, :3] - poses[5][1][:3, :3]).max() > 0.1


# ---- bad input: one line naming the file and what was expected
# ------------------------------------


@pytest.fixture()
def release(tmp_path):
    root, _ = make_release(tmp_path, {11: 2}, rendered=False)
    return root


def _raises(root, match, **kw):
    with pytest.raises(InputError, match=match) as info:
        rgbdv2.read_rgbdv2(root, **kw)
    assert "\n" not in str(info.value)
    return info.value


def test_missing_folders(tmp_path, release):
    err = _raises(tmp_path / "nowhere", "imgs")
    assert "expected" in err.expected
    import shutil

    shutil.rmtree(release / "pc")
    assert _raises(release, "pose folder").where == str(release / "pc")


def test_missing_depth_for_colour(release):
    (release / "imgs/scene_11/00001-depth.png").unlink()
    err = _raises(release, "depth PNG of 00001-color.png")
    assert err.where.endswith("00001-depth.png")


@pytest.mark.parametrize(
    "line, match",
    [
        ("1 0 0 0 0.1 0.2", "expected 7 numbers"),
        ("1 0 0 0 0.1 0.2 x", "non-numeric"),
        ("2 0 0 0 0.1 0.2 0.3", "unit quaternion"),
        ("1 0 0 nan 0.1 0.2 0.3", "inf/NaN"),
    ],
)
def test_bad_pose_line(release, line, match):
    pose_file = release / "pc/11.pose"
    lines = pose_file.read_text().splitlines()
    pose_file.write_text(lines[0] + "\n" + line + "\n")
    assert _raises(release, match).where == f"{pose_file}:2"


def test_pose_count_mismatch_and_missing_pose_file(release):
    pose_file = release / "pc/11.pose"
    pose_file.write_text(pose_file.read_text().splitlines()[0] + "\n")
    assert _raises(release, r"one pose line per frame .*2 frames.*found 1").where == str(pose_file)
    pose_file.unlink()
    assert _raises(release, "pose file").where == str(pose_file)


def test_wrong_image_size(release):
    write_depth(release / "imgs/scene_11/00000-depth.png", np.full((240, 320), 1.0))
    _raises(release, "expected a 640x480 depth image.*found 320x240")


def test_unreadable_png(release):
    (release / "imgs/scene_11/00000-color.png").write_bytes(b"not a png")
    _raises(release, "not a readable image")


def test_unknown_scene_and_split(release):
    err = _raises(release, "scenes present", scenes=["scene_03"])
    assert err.where.endswith("scene_03")
    _raises(release, "expected a scene name", scenes=["kitchen"])
    _raises(release, "matr, all-test", split="random")


def test_scene_outside_matr_split(tmp_path):
    root, _ = make_release(tmp_path, {15: 1}, rendered=False)
    _raises(root, "scene_01..scene_14")
    assert rgbdv2.read_rgbdv2(root, split="all-test")[0].split == "test"


def test_detect_rejects_other_layouts(tmp_path):
    assert not rgbdv2.detect(tmp_path)
    (tmp_path / "imgs/scene_01").mkdir(parents=True)
    assert not rgbdv2.detect(tmp_path)  # no pc/*.pose


def test_end_to_end_prepare(tmp_path):
    """Release fixture -> data prepare (2-frame fragments, format default overlap 0.3) -> GT
    residual small."""
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import load_pairs
    from tests.data.rgbd_scene import gt_alignment_residual

    make_release(tmp_path / "src", {11: 4})
    summary = prepare_dataset(tmp_path / "src", tmp_path / "out", PrepareOptions(fragment_frames=2))
    assert summary.provenance.format == "rgbdv2"
    assert summary.provenance.parameters["overlap_threshold"] == 0.3
    pairs = load_pairs(tmp_path / "out", "test")
    assert [p.pair_id for p in pairs] == ["scene_11/scene_11/00000", "scene_11/scene_11/00002"]
    for pair in pairs:
        assert pair.dataset == "rgbdv2" and pair.overlap > 0.9
        assert (
            gt_alignment_residual(pair) < 0.006
        )  # measured ~0.002 m; a 2 cm / 1 deg pose error gives ~0.02
