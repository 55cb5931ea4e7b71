"""The renderer's named parts: per-triangle values (runtime.Triangles), per-pixel hits
(render.Hits) and the (H, W) image-size convention, pinned on a tiny hand-built scene.

The pinned numbers were produced by the renderer before its split into a package, when all
per-triangle values lived in one ``(22, T)`` array read at row offsets (texture coordinates
0:2 / 2:4 / 4:6, normals 6:9 / 9:12 / 12:15, cell 15:17, texels per metre 17, tint 18:21,
emissive 21): the named fields must hold exactly those values.
"""

from __future__ import annotations

import numpy as np
import pytest

from mincd_bench.data.synthetic import intrinsics
from mincd_bench.data.synthetic.render import albedo, cast, render
from mincd_bench.data.synthetic.runtime import SceneRuntime
from mincd_bench.data.synthetic.scene import (
    BOX,
    CYL,
    SPHERE,
    TEX,
    CameraPath,
    Part,
    SceneSpec,
    Sensor,
)

SIZE = (6, 8)  # (H, W)


def _pose(xyz, yaw=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.eye(4)
    out[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    out[:3, 3] = xyz
    return out


@pytest.fixture(scope="module")
def tiny() -> SceneRuntime:
    """A turned box (material a, tinted), an emissive cylinder and an ellipsoid (material b) in
    front of a camera at (0, 0, 1) looking along +x."""
    tex = {"a": np.full((TEX, TEX, 3), 100, np.uint8), "b": np.full((TEX, TEX, 3), 200, np.uint8)}
    parts = [
        Part(
            BOX,
            np.array([0.2, 2.0, 1.0]),
            _pose((2.0, 0.0, 1.0), 0.3),
            "a",
            (0.5, 0.25),
            (0.1, 0.2),
            (1.0, 0.5, 0.25),
        ),
        Part(
            CYL,
            np.array([0.4, 0.4, 0.6]),
            _pose((1.5, 0.6, 1.0)),
            "b",
            (0.3, 0.3),
            (0.0, 0.0),
            emissive=True,
        ),
        Part(
            SPHERE, np.array([0.3, 0.3, 0.4]), _pose((1.2, -0.5, 1.0)), "b", (0.2, 0.2), (0.5, 0.5)
        ),
    ]
    spec = SceneSpec(
        "tiny",
        "chess",
        np.array([4.0, 4.0, 3.0]),
        parts,
        tex,
        [(np.array([0.5, 0.0, 2.0]), np.ones(3), True)],
        np.full(3, 0.3),
        [],
        CameraPath(),
        Sensor(),
    )
    return SceneRuntime(spec, SIZE, np.array([[6.0, 0, 3.5], [0, 6.0, 2.5], [0, 0, 1]]))


CAMERA = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1.0], [0, 0, 0, 1]], float)

# triangle -> (part, tex v0, d1, d2, normal v0, d1, d2, cell, texels per metre, tint, emissive)
TRIANGLES = {
    0: (
        0,
        (2.1, 2.2),
        (0, -4),
        (-4, -4),
        (-0.9553365, -0.29552022, 0),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0),
        2048,
        (1, 0.5, 0.25),
        False,
    ),
    5: (
        0,
        (-0.1, 2.2),
        (0.4, -4),
        (0, -4),
        (0.29552022, -0.9553365, 0),
        (0, 0, 0),
        (0, 0, 0),
        (0, 0),
        2048,
        (1, 0.5, 0.25),
        False,
    ),
    12: (
        1,
        (0, 1),
        (0.1308997, 0),
        (0.1308997, -2),
        (1, 0, 0),
        (-0.01921472, 0.19509032, 0),
        (-0.01921472, 0.19509032, 0),
        (1, 0),
        1706.6666,
        (1, 1, 1),
        True,
    ),
    80: (
        1,
        (0, 0),
        (0.37038016, 0.55431306),
        (0.47140452, 0.47140452),
        (0, 0, -1),
        (0, 0, 0),
        (0, 0, 0),
        (1, 0),
        1706.6666,
        (1, 1, 1),
        True,
    ),
    140: (
        2,
        (0.5, 0.5),
        (0.14631774, 0),
        (0.14350629, 0.028545175),
        (0, 0, 1),
        (0.25635377, 0, -0.03341697),
        (0.25142798, 0.050012138, -0.03341697),
        (1, 0),
        2560,
        (1, 1, 1),
        False,
    ),
    700: (
        2,
        (1.6780972, 0.6950903),
        (0, 0.18759312),
        (0.14726216, 0.18759312),
        (0, 0.9890544, -0.14755136),
        (0, -0.034075547, -0.14912254),
        (-0.18630713, -0.0524252, -0.14912254),
        (1, 0),
        2560,
        (1, 1, 1),
        False,
    ),
}


def test_triangle_fields_hold_the_old_row_values(tiny):
    t = tiny.triangles
    assert (
        t.tex.v0.shape == (2, 1100) and t.normal.d2.shape == (3, 1100) and t.tint.shape == (3, 1100)
    )
    assert np.bincount(t.part).tolist() == [
        12,
        128,
        960,
    ]  # box, cylinder (32 sides + caps), ellipsoid
    for i, (part, tex0, tex1, tex2, n0, n1, n2, cell, texels, tint, emissive) in TRIANGLES.items():
        assert t.part[i] == part and t.emissive[i] == emissive
        for got, want in (
            (t.tex.v0, tex0),
            (t.tex.d1, tex1),
            (t.tex.d2, tex2),
            (t.normal.v0, n0),
            (t.normal.d1, n1),
            (t.normal.d2, n2),
            (t.cell, cell),
            (t.texels_per_metre, texels),
            (t.tint, tint),
        ):
            np.testing.assert_allclose(got[..., i], want, rtol=1e-6, atol=1e-7)


def test_hits_of_a_tiny_frame(tiny):
    assert (tiny.h, tiny.w) == SIZE and tiny.dirs.shape == (3, 48)
    hits = cast(tiny, CAMERA)
    parts = np.where(hits.good, hits.surface.part, -1).reshape(SIZE)
    assert parts.tolist() == [
        [-1] * 8,
        [-1, 0, 0, 0, 0, -1, -1, -1],
        [-1, 1, 0, 0, 0, 0, 2, -1],
        [-1, 1, 0, 0, 0, 0, 2, -1],
        [-1, 0, 0, 0, 0, -1, -1, -1],
        [-1] * 8,
    ]
    assert not hits.z[~hits.good].any()
    # pixel (row 2, col 1): the cylinder; (2, 4): the box; (3, 6): the ellipsoid
    for pixel, z, tex, normal, cos, point in (
        (
            17,
            1.3086134,
            (0.09137261, 0.63649637),
            (-0.9569326, -0.27372202, 0),
            0.9856881,
            (1.3086134, 0.5452556, 1.1090511),
        ),
        (
            20,
            1.9454753,
            (0.37753773, 0.55150855),
            (-0.9553365, -0.29552022, 0),
            0.9243132,
            (1.9454753, -0.16212295, 1.162123),
        ),
        (
            30,
            1.0769926,
            (0.56015134, 0.9487468),
            (-0.85985535, 0.3582434, -0.3545078),
            0.90156525,
            (1.0769926, -0.44874692, 0.9102506),
        ),
    ):
        np.testing.assert_allclose(hits.z[pixel], z, rtol=1e-6)
        np.testing.assert_allclose(hits.tex[:, pixel], tex, rtol=1e-5)
        np.testing.assert_allclose(hits.normal[:, pixel], normal, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(hits.cos[pixel], cos, rtol=1e-6)
        np.testing.assert_allclose(hits.points[:, pixel], point, rtol=1e-6)
    assert hits.surface.emissive.reshape(SIZE)[2:4, 1].all() and hits.surface.emissive.sum() == 2
    colour = albedo(tiny, hits)
    np.testing.assert_allclose(
        colour[20], np.array([100, 50, 25]) / 255, rtol=1e-5
    )  # texture 100 x tint
    np.testing.assert_allclose(colour[17], np.full(3, 200 / 255), rtol=1e-5)
    rgb, depth = render(tiny, CAMERA, np.random.default_rng(0))
    assert rgb.shape == (*SIZE, 3) and depth.shape == SIZE
    assert rgb.reshape(-1, 3)[[17, 20, 30]].tolist() == [
        [125, 111, 107],
        [89, 44, 23],
        [116, 111, 106],
    ]
    assert (depth == 65535).all()  # every hit pixel lies on a depth edge of this 8x6 frame


def test_intrinsics_scale_with_height_and_width():
    """``image_size`` is (H, W): a quarter of 480x640 scales K by 1/4 about pixel centres; a
    non-uniform size scales each axis by its own factor."""
    np.testing.assert_allclose(
        intrinsics("7scenes", "chess", (120, 160)),
        [[146.25, 0, 79.625], [0, 146.25, 59.625], [0, 0, 1]],
    )
    np.testing.assert_allclose(
        intrinsics("7scenes", "chess", (240, 160)),
        [[146.25, 0, 79.625], [0, 292.5, 119.75], [0, 0, 1]],
    )
