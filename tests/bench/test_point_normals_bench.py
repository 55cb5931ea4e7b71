"""benchmarks/point_normals.py: its reference (a grid mesh of a depth map) on planes it knows
exactly."""

from __future__ import annotations

import numpy as np

from tests.scripts import load_script

K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])


def _plane_depth(normal: np.ndarray, offset: float, k: np.ndarray, size=(48, 64)) -> np.ndarray:
    """Depth of the plane ``n . x = offset`` (camera frame) along every pixel's ray."""
    v, u = np.mgrid[0 : size[0], 0 : size[1]].astype(np.float64)
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1)
    return offset / (rays @ normal)


def test_the_depth_mesh_of_a_tilted_plane_has_its_normal_at_every_vertex_and_stride():
    bench = load_script("benchmarks/point_normals.py", "point_normals_bench")
    normal = np.array([0.3, -0.2, -1.0])
    normal /= np.linalg.norm(normal)
    depth = _plane_depth(normal, -1.5, K)
    depth[10:14, 20:30] = 0.0  # a hole: its pixels make no vertex
    for stride in (1, 2, 4):
        d, k = bench.block_depth(depth, K, stride)
        vertices, normals = bench.depth_mesh_normals(d, k)
        # on the plane: exactly at stride 1; a block's mean depth is off its centre's by a little
        # (depth is not linear in the pixel), growing with the block's area
        tol = 1e-9 if stride == 1 else 3e-5 * stride**2
        np.testing.assert_allclose(vertices @ normal, -1.5, atol=tol, rtol=0)
        np.testing.assert_allclose(
            normals, np.broadcast_to(normal, normals.shape), atol=tol, rtol=0
        )
        # every valid pixel is a vertex (coarser blocks of this steep plane cross the 5 % jump rule)
        if stride == 1:
            assert len(vertices) == (d > 0).sum() == 48 * 64 - 40
    assert (
        bench.block_depth(depth, K, 4)[0].shape == (12, 16)
        and (bench.block_depth(depth, K, 4)[0] == 0).sum() == 6
    )


def test_no_triangle_crosses_a_depth_jump():
    bench = load_script("benchmarks/point_normals.py", "point_normals_bench")
    depth = np.full((8, 8), 2.0)
    depth[:, 4:] = (
        3.0  # a step of 50 % of the depth: the two sides are two planes facing the camera
    )
    vertices, normals = bench.depth_mesh_normals(
        depth, np.array([[8.0, 0, 3.5], [0, 8.0, 3.5], [0, 0, 1]])
    )
    np.testing.assert_allclose(
        normals, np.broadcast_to([0.0, 0.0, -1.0], normals.shape), atol=1e-12
    )
    assert len(vertices) == 64


def test_line_angles_ignore_the_side_and_count_it():
    bench = load_script("benchmarks/point_normals.py", "point_normals_bench")
    a = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.0, -1.0], [0.0, np.sin(0.1), np.cos(0.1)], [0.0, 1.0, 0.0]])
    angles, opposite = bench.line_angles(a, b)
    np.testing.assert_allclose(angles, [0.0, np.degrees(0.1), 90.0], atol=1e-9)
    assert opposite.tolist() == [True, False, False]
