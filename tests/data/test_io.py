"""File readers: depth units/invalid values, image modes, pose/intrinsics validation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mincd_bench.data import io
from mincd_bench.errors import InputError


def test_read_depth_units_invalid_and_max(tmp_path):
    raw = np.array([[0, 1000, 65535], [2500, 7000, 6000]], dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), raw)
    depth = io.read_depth(tmp_path / "d.png")
    assert depth.dtype == np.float32
    np.testing.assert_allclose(depth, [[0, 1.0, 0], [2.5, 0, 6.0]])
    # other scale, nothing invalid but 0
    depth = io.read_depth(tmp_path / "d.png", scale=5000.0, invalid=(0,), max_depth=20.0)
    np.testing.assert_allclose(depth, [[0, 0.2, 13.107], [0.5, 1.4, 1.2]], rtol=1e-6)


def test_read_depth_rejects_8bit_and_garbage(tmp_path):
    cv2.imwrite(str(tmp_path / "d8.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError, match="16-bit single-channel"):
        io.read_depth(tmp_path / "d8.png")
    (tmp_path / "bad.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(InputError, match="not a readable image") as err:
        io.read_depth(tmp_path / "bad.png")
    assert "bad.png" in str(err.value)
    with pytest.raises(InputError, match="found nothing"):
        io.read_depth(tmp_path / "missing.png")


def test_read_color_gray_rgb_order_and_resize(tmp_path):
    bgr = np.zeros((6, 8, 3), np.uint8)
    bgr[..., 0] = 255  # blue in BGR
    cv2.imwrite(str(tmp_path / "c.png"), bgr)
    rgb = io.read_color(tmp_path / "c.png")
    assert rgb.shape == (6, 8, 3) and rgb[0, 0].tolist() == [0, 0, 255]
    assert io.read_color(tmp_path / "c.png", size=(3, 4)).shape == (3, 4, 3)
    gray = io.read_gray(tmp_path / "c.png", size=(12, 16))
    assert gray.shape == (12, 16) and gray.dtype == np.uint8
    assert io.image_size(tmp_path / "c.png") == (6, 8)


def test_read_pose_valid_and_invalid(tmp_path):
    c, s = np.cos(0.3), np.sin(0.3)
    pose = np.array([[c, -s, 0, 1], [s, c, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]])
    np.savetxt(tmp_path / "p.txt", pose)
    np.testing.assert_allclose(io.read_pose(tmp_path / "p.txt"), pose)
    np.savetxt(tmp_path / "p3.txt", np.eye(3))
    with pytest.raises(InputError, match="4x4"):
        io.read_pose(tmp_path / "p3.txt")
    scaled = pose.copy()
    scaled[:3, :3] *= 1.1
    np.savetxt(tmp_path / "ps.txt", scaled)
    with pytest.raises(InputError, match="rigid") as err:
        io.read_pose(tmp_path / "ps.txt")
    assert "ps.txt" in str(err.value)
    reflect = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InputError, match="det"):
        io.check_rigid(reflect, "here")
    (tmp_path / "inf.txt").write_text(" ".join(["inf"] * 16))
    with pytest.raises(InputError, match="finite"):
        io.read_pose(tmp_path / "inf.txt")
    (tmp_path / "txt.txt").write_text("a b c")
    with pytest.raises(InputError, match="non-numeric"):
        io.read_pose(tmp_path / "txt.txt")


def test_read_intrinsics_default_and_checks(tmp_path):
    default = np.array([[585.0, 0, 320], [0, 585, 240], [0, 0, 1]])
    np.testing.assert_allclose(io.read_intrinsics(tmp_path / "none.txt", default=default), default)
    with pytest.raises(InputError, match="3x3"):
        io.read_intrinsics(tmp_path / "none.txt")
    np.savetxt(tmp_path / "k.txt", default * np.array([[2], [2], [1]]))
    assert io.read_intrinsics(tmp_path / "k.txt")[0, 0] == 1170.0
    np.savetxt(tmp_path / "kbad.txt", -default)
    with pytest.raises(InputError, match="pinhole"):
        io.read_intrinsics(tmp_path / "kbad.txt")


def test_require_helpers(tmp_path):
    (tmp_path / "f").write_text("x")
    assert io.require_file(tmp_path / "f", "a file") == tmp_path / "f"
    assert io.require_dir(tmp_path, "a folder") == tmp_path
    with pytest.raises(InputError, match="found a file"):
        io.require_dir(tmp_path / "f", "the dataset root")
    with pytest.raises(InputError, match="found a folder"):
        io.require_file(tmp_path, "a pose")


def test_resize_depth_reads_the_pixel_nearest_each_block_centre():
    import numpy as np

    from mincd_bench.data.io import resize_depth

    rows, cols = np.mgrid[0:480, 0:640]
    depth = (rows * 1000 + cols).astype(np.float32)
    small = resize_depth(depth, (120, 160))
    i, j = np.mgrid[0:120, 0:160]
    # pixel centre (j + 0.5) * 4 - 0.5 = 4j + 1.5 -> source pixel 4j + 2 (INTER_NEAREST read 4j)
    assert np.array_equal(small, ((4 * i + 2) * 1000 + 4 * j + 2).astype(np.float32))
    assert resize_depth(depth, (480, 640)) is depth
    odd = resize_depth(depth[:9, :9], (3, 3))  # factor 3: the exact centre 3j + 1
    assert odd.tolist() == [[1001.0 + 3 * a + 3000 * b for a in range(3)] for b in range(3)]
