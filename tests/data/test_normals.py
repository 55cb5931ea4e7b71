"""Surface normals: image normals of a depth map (plane, sphere, a depth jump), the normal-map file
(round trip, bad files), resizing, the checks, and prepare's point normals (plane, sphere)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mincd_bench.data.normals import (
    check_normal_map,
    decode_normals,
    depth_normals,
    encode_normals,
    normal_map_path,
    pixel_rays,
    read_normal_map,
    resize_normals,
    write_normal_map,
)
from mincd_bench.data.prepare import estimate_normals
from mincd_bench.errors import InputError

K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])  # 64 x 48
SIZE = (48, 64)


def _plane(normal, offset):
    """Depth of the plane ``n . X = offset`` (n unit, facing the camera: offset < 0) and its
    normal."""
    n = np.asarray(normal, np.float64) / np.linalg.norm(normal)
    rays = pixel_rays(SIZE, K)
    return offset / (rays @ n), n


def _sphere(center, radius):
    """Depth of the near side of a sphere (0 where a ray misses it) and its exact outward
    normals."""
    rays = pixel_rays(SIZE, K)
    c = np.asarray(center, np.float64)
    a = (rays * rays).sum(-1)
    b = rays @ c
    disc = b * b - a * (c @ c - radius * radius)
    t = np.where(disc > 0, (b - np.sqrt(np.maximum(disc, 0))) / a, 0.0)
    points = rays * t[..., None]
    return t, (points - c) / radius, disc > 0


def _angle_deg(a, b):
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_depth_normals_of_a_plane_are_its_normal_inside_and_zero_on_the_border():
    depth, n = _plane([0.2, -0.3, -1.0], -1.5)
    out = depth_normals(depth.astype(np.float32), K)
    assert out.shape == (48, 64, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out[1:-1, 1:-1], np.broadcast_to(n, (46, 62, 3)), atol=1e-4, rtol=0)
    for border in (out[0], out[-1], out[:, 0], out[:, -1]):
        assert np.all(border == 0)


def test_depth_normals_face_the_camera_whichever_way_the_plane_is_given():
    depth, n = _plane([-0.2, 0.3, 1.0], 1.5)  # the same plane, its normal given facing away
    out = depth_normals(depth.astype(np.float32), K)
    np.testing.assert_allclose(out[10, 20], -n, atol=1e-4, rtol=0)


def test_depth_normals_of_a_sphere_are_within_half_a_degree_of_the_exact_ones():
    depth, exact, hit = _sphere([0.1, 0.0, 3.0], 1.0)
    out = depth_normals(depth.astype(np.float32), K)
    rays = pixel_rays(SIZE, K)
    frontal = hit & (_angle_deg(-exact, rays) < 60.0)  # away from the grazing rim
    inside = cv2.erode(frontal.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert inside.sum() > 300 and np.all(np.linalg.norm(out[inside], axis=-1) > 0)
    assert float(_angle_deg(out[inside], exact[inside]).max()) < 0.5
    assert np.all(out[~hit] == 0)  # no depth: no normal


def test_a_depth_jump_leaves_its_pixels_without_a_normal():
    depth, _ = _plane([0.0, 0.0, -1.0], -2.0)
    depth[:, 32:] = 1.0  # a step from 2 m to 1 m between columns 31 and 32
    out = depth_normals(depth.astype(np.float32), K)
    assert np.all(out[1:-1, 31:33] == 0)
    np.testing.assert_allclose(
        out[1:-1, 30], np.broadcast_to([0.0, 0.0, -1.0], (46, 3)), atol=1e-6, rtol=0
    )
    np.testing.assert_allclose(
        out[1:-1, 33], np.broadcast_to([0.0, 0.0, -1.0], (46, 3)), atol=1e-6, rtol=0
    )


def test_a_normal_map_file_round_trips_within_the_16_bit_step(tmp_path):
    depth, _, _ = _sphere([0.0, 0.0, 2.0], 0.8)
    normals = depth_normals(depth.astype(np.float32), K)
    path = tmp_path / "frame-000003.normal.png"
    write_normal_map(path, normals)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (48, 64, 3)
    back = read_normal_map(path)
    valid = np.linalg.norm(normals, axis=-1) > 0
    assert np.abs(back - normals)[valid].max() <= 1.0 / 65535 + 1e-7  # half a step of 2 / 65535
    assert np.all(back[~valid] == 0) and np.all(raw[~valid] == 0)
    # the PNG's channel order: R, G, B = x, y, z (OpenCV writes BGR)
    assert encode_normals(np.array([[[1.0, 0.0, -1.0]]]))[0, 0].tolist() == [1, 32768, 65535]
    np.testing.assert_allclose(
        decode_normals(np.array([[[1, 32768, 65535]]], np.uint16))[0, 0],
        [1.0, 32768 / 65535 * 2 - 1, 1 / 65535 * 2 - 1],
        atol=1e-7,
        rtol=0,
    )


def test_a_missing_or_8_bit_normal_map_is_one_input_error(tmp_path):
    with pytest.raises(InputError, match="expected a normal map .frame-XXXXXX.normal.png"):
        read_normal_map(tmp_path / "frame-000000.normal.png")
    eight = tmp_path / "frame-000001.normal.png"
    cv2.imwrite(str(eight), np.full((4, 5, 3), 128, np.uint8))
    with pytest.raises(
        InputError,
        match=r"expected a 16-bit 3-channel PNG normal map, found uint8 of shape \(4, 5, 3\)",
    ):
        read_normal_map(eight)


def test_normal_map_path_is_beside_the_colour_frame():
    assert (
        str(normal_map_path("/d/seq-01/frame-000042.color.jpg"))
        == "/d/seq-01/frame-000042.normal.png"
    )
    assert str(normal_map_path("a/b/img7.png")) == "a/b/img7.normal.png"


def test_resize_averages_and_drops_the_cells_with_a_hole():
    n = np.float32([0.0, 0.6, -0.8])
    normals = np.broadcast_to(n, (8, 12, 3)).copy()
    normals[1, 1] = 0.0  # no normal here: its 2 x 2 cell has none after halving
    half = resize_normals(normals, (4, 6))
    assert half.shape == (4, 6, 3)
    assert np.all(half[0, 0] == 0)
    mask = np.ones((4, 6), bool)
    mask[0, 0] = False
    np.testing.assert_allclose(half[mask], np.broadcast_to(n, (23, 3)), atol=1e-6, rtol=0)
    assert resize_normals(normals, (8, 12)) is normals
    tilted = np.zeros((2, 2, 3), np.float32)
    tilted[:, 0], tilted[:, 1] = [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]
    np.testing.assert_allclose(
        resize_normals(tilted, (1, 1))[0, 0], [np.sqrt(0.5), 0.0, -np.sqrt(0.5)], atol=1e-6
    )


def test_check_normal_map_verifies_size_unit_length_and_facing():
    depth, _ = _plane([0.2, -0.3, -1.0], -1.5)
    normals = depth_normals(depth.astype(np.float32), K)
    stats = check_normal_map(normals, SIZE, K, "n.png")
    assert stats["pixels"] == 46 * 62 and stats["max_unit_error"] < 1e-6
    with pytest.raises(
        InputError,
        match=r"n.png: expected a normal map of the image's size \(64, 48\) \(w, h\), "
        r"found \(32, 24\)",
    ):
        check_normal_map(normals[::2, ::2], SIZE, K, "n.png")
    with pytest.raises(InputError, match="expected unit normals"):
        check_normal_map(normals * 1.01, SIZE, K, "n.png")
    with pytest.raises(InputError, match=f"found {46 * 62} pixels facing away"):
        check_normal_map(-normals, SIZE, K, "n.png")


def test_prepares_point_normals_of_a_plane_and_a_sphere_face_the_first_camera():
    rng = np.random.default_rng(0)
    n = np.array([0.2, -0.3, -1.0]) / np.linalg.norm([0.2, -0.3, -1.0])
    u, v = np.linalg.svd(n[None])[2][1:]  # two directions in the plane
    xy = rng.uniform(-0.5, 0.5, (2000, 2))
    plane = (
        -1.5 * n + xy[:, :1] * u + xy[:, 1:] * v
    )  # n . X = -1.5: the origin on the normal's side
    got = estimate_normals(plane, 0.02)
    assert got.shape == (2000, 3) and got.dtype == np.float32
    assert float(_angle_deg(got, np.broadcast_to(n, got.shape)).max()) < 0.01
    c = np.array([0.0, 0.0, 3.0])
    d = rng.normal(size=(80000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] < -0.5]  # seen from the origin (a point of the sphere faces it where d_z < -1/3)
    got = estimate_normals(c + d, 0.02)
    assert len(d) == 20074  # ~6400 points / m2: ~50 within the 5 cm radius, 16 kept
    assert float(_angle_deg(got, d).max()) < 2.0  # PCA of a curved patch (measured: 1.59 degrees)
