"""A scene turned into arrays for the renderer, at one image size: :class:`SceneRuntime`.

The parts become triangle meshes in one open3d ``RaycastingScene``; everything the renderer needs
per pixel is precomputed per triangle (:class:`Triangles`), so a pixel only gathers its
triangle's values and interpolates with the hit's barycentric coordinates; the textures become
one mip-mapped atlas image (:class:`MipAtlas`) that a single ``cv2.remap`` samples at any level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np

from mincd_bench.data.synthetic.scene import BOX, CYL, TEX, Part, SceneSpec
from mincd_bench.data.synthetic.seeds import crc

MIP_LEVELS = 6
# the fixed noise images are this much larger than the frame (see SceneRuntime.noise)
NOISE_MARGIN = 64


def _unit_mesh(shape: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` and triangles ``(T, 3)`` of the unit primitive (extents 1, centred)."""
    if shape == BOX:
        v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
        return v, np.array(tris)
    if shape == CYL:
        n = 32
        ang = 2 * np.pi * np.arange(n) / n
        ring = np.stack([0.5 * np.cos(ang), 0.5 * np.sin(ang)], 1)
        v = np.concatenate(
            [
                np.c_[ring, -0.5 * np.ones(n)],
                np.c_[ring, 0.5 * np.ones(n)],
                [[0, 0, -0.5], [0, 0, 0.5]],
            ]
        )
        k, k1 = np.arange(n), (np.arange(n) + 1) % n
        tris = np.concatenate(
            [
                np.c_[k, k1, k1 + n],
                np.c_[k, k1 + n, k + n],
                np.c_[np.full(n, 2 * n), k1, k],
                np.c_[np.full(n, 2 * n + 1), k + n, k1 + n],
            ]
        )
        return v, tris
    lat, lon = 16, 32
    th = np.pi * np.arange(1, lat) / lat
    ph = 2 * np.pi * np.arange(lon) / lon
    ring = 0.5 * np.stack(
        [
            np.sin(th)[:, None] * np.cos(ph),
            np.sin(th)[:, None] * np.sin(ph),
            np.cos(th)[:, None] * np.ones(lon),
        ],
        -1,
    ).reshape(-1, 3)
    v = np.concatenate([[[0, 0, 0.5]], ring, [[0, 0, -0.5]]])
    idx = 1 + np.arange((lat - 1) * lon).reshape(lat - 1, lon)
    tris = [(0, idx[0, j], idx[0, (j + 1) % lon]) for j in range(lon)]
    for i in range(lat - 2):
        for j in range(lon):
            a, b, c, d = idx[i, j], idx[i, (j + 1) % lon], idx[i + 1, (j + 1) % lon], idx[i + 1, j]
            tris += [(a, d, c), (a, c, b)]
    last = len(v) - 1
    tris += [(last, idx[-1, (j + 1) % lon], idx[-1, j]) for j in range(lon)]
    return v, np.array(tris)


_UNIT = {}


def _mesh(shape):
    if shape not in _UNIT:
        _UNIT[shape] = _unit_mesh(shape)
    return _UNIT[shape]


@dataclass(frozen=True)
class MipAtlas:
    """Every texture of a scene in one image: per mip level a grid of wrap-padded tiles (tile
    ``k`` in cell ``(k % cols, k // cols)``), the ``MIP_LEVELS`` levels side by side, so one remap
    samples any level per pixel.

    Attributes:
        image: ``(rows * (TEX + 2), width, 3)`` uint8.
        size: ``(MIP_LEVELS + 1,)`` float32 tile side per level (the extra last level repeats the
            last).
        x, y: ``(MIP_LEVELS + 1,)`` float32 remap coordinate of texel (0, 0)'s centre in cell (0, 0)
            of each level; cell ``c`` is ``c * (size + 2)`` further.
        cells: texture name -> ``(2,)`` float32 atlas cell (column, row).
    """

    image: np.ndarray
    size: np.ndarray
    x: np.ndarray
    y: np.ndarray
    cells: dict[str, np.ndarray]

    @classmethod
    def build(cls, textures: dict[str, np.ndarray]) -> MipAtlas:
        names = sorted(textures)
        n = len(names)
        cols = max(1, math.ceil(math.sqrt(n)))
        rows = math.ceil(n / cols)
        cells = np.array([(k % cols, k // cols) for k in range(n)], np.float32)
        levels = []
        tiles = [textures[name] for name in names]
        for lvl in range(MIP_LEVELS):
            s = TEX >> lvl
            c = s + 2
            level = np.zeros((rows * c, cols * c, 3), np.uint8)
            for k, tile in enumerate(tiles):
                x, y = int(cells[k, 0]) * c, int(cells[k, 1]) * c
                level[y : y + c, x : x + c] = np.pad(tile, ((1, 1), (1, 1), (0, 0)), mode="wrap")
            levels.append(level)
            tiles = [cv2.resize(t, (s // 2, s // 2), interpolation=cv2.INTER_AREA) for t in tiles]
        image = np.zeros((levels[0].shape[0], sum(lv.shape[1] for lv in levels), 3), np.uint8)
        origin = np.zeros((MIP_LEVELS + 1, 2), np.float32)
        x = 0
        for lvl, lv in enumerate(levels):
            image[: lv.shape[0], x : x + lv.shape[1]] = lv
            origin[lvl, 0] = x
            x += lv.shape[1]
        origin[-1] = origin[-2]
        size = np.array(
            [TEX >> min(lvl, MIP_LEVELS - 1) for lvl in range(MIP_LEVELS + 1)], np.float32
        )
        return cls(
            image,
            size,
            origin[:, 0] + 0.5,
            origin[:, 1] + 0.5,
            {name: cells[k] for k, name in enumerate(names)},
        )


@dataclass(frozen=True)
class Barycentric:
    """An attribute linear over each triangle: its value at vertex 0 and the deltas to vertices 1
    and 2, each ``(C, T)`` float32 (per triangle, or per pixel once gathered)."""

    v0: np.ndarray
    d1: np.ndarray
    d2: np.ndarray

    def take(self, tri: np.ndarray) -> Barycentric:
        return Barycentric(*(np.take(a, tri, axis=-1) for a in (self.v0, self.d1, self.d2)))

    def at(self, bu: np.ndarray, bv: np.ndarray) -> np.ndarray:
        """The value at barycentric coordinates ``(bu, bv)`` (weights of vertices 1 and 2)."""
        return self.v0 + bu * self.d1 + bv * self.d2


@dataclass(frozen=True)
class Triangles:
    """What the renderer reads per triangle, channel-first over the ``T`` triangles of a scene
    (or, after :meth:`take`, over pixels).

    Attributes:
        tex: texture coordinates in tiles ``(2, T)`` (u, v). Flat faces (boxes, caps, ellipsoid
            poles) use the two local axes across the face's dominant normal axis, signed so that
            pictures read left to right from the front; curved faces use (angle x radius, -z),
            unwrapped within each triangle.
        normal: world vertex normals ``(3, T)`` (flat for boxes; analytic for cylinders and
            ellipsoids).
        cell: ``(2, T)`` atlas cell of the material (:class:`MipAtlas`).
        texels_per_metre: ``(T,)`` along the finer texture axis.
        tint: ``(3, T)`` RGB multiplier of the texture.
        emissive: ``(T,)`` bool, drawn unshaded (lamps, windows).
        part: ``(T,)`` int32 index of the triangle's part in ``SceneSpec.parts``.
    """

    tex: Barycentric
    normal: Barycentric
    cell: np.ndarray
    texels_per_metre: np.ndarray
    tint: np.ndarray
    emissive: np.ndarray
    part: np.ndarray

    def take(self, tri: np.ndarray) -> Triangles:
        """The values of triangles ``tri (N,)``: ``(C, N)`` per field."""

        def pick(value):
            return (
                value.take(tri) if isinstance(value, Barycentric) else np.take(value, tri, axis=-1)
            )

        return Triangles(*(pick(getattr(self, f.name)) for f in fields(self)))


def _part_triangles(
    p: Part, tri_local: np.ndarray, cell: np.ndarray, index: int
) -> dict[str, np.ndarray]:
    """Per-triangle values of part ``p`` (float64, triangle-major ``(T, ...)``; see
    :class:`Triangles`).

    ``tri_local (T, 3, 3)``: vertex positions in the part frame.
    """
    half = np.maximum(np.asarray(p.size, np.float64) / 2, 1e-9)
    e1, e2 = tri_local[:, 1] - tri_local[:, 0], tri_local[:, 2] - tri_local[:, 0]
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    outward = np.sign(np.einsum("ti,ti->t", n, tri_local.mean(1))) + (
        np.einsum("ti,ti->t", n, tri_local.mean(1)) == 0
    )
    n *= outward[:, None]
    flat = (p.shape == BOX) | (np.abs(n[:, 2]) > 0.8)
    ax = np.argmax(np.abs(n), axis=1)
    sign = np.sign(n[np.arange(len(n)), ax])[:, None]
    x, y, z = tri_local[..., 0], tri_local[..., 1], tri_local[..., 2]
    a_flat = np.select([ax[:, None] == 0, ax[:, None] == 1], [sign * y, -sign * x], x)
    b_flat = np.where(ax[:, None] == 2, y, -z)
    ang = np.arctan2(y, x)
    ang[:, 1:] = ang[:, :1] + (ang[:, 1:] - ang[:, :1] + np.pi) % (2 * np.pi) - np.pi
    a = np.where(flat[:, None], a_flat, ang * half[0])
    b = np.where(flat[:, None], b_flat, -z)
    tu = a / p.scale[0] + p.offset[0]
    tv = b / p.scale[1] + p.offset[1]
    if p.shape == BOX:
        normals = np.repeat(n[:, None], 3, axis=1)
    else:
        normals = tri_local / half**2
        if p.shape == CYL:
            normals[..., 2] = 0
            normals = np.where(flat[:, None, None], n[:, None], normals)
        normals /= np.maximum(np.linalg.norm(normals, axis=2, keepdims=True), 1e-12)
    normals = normals @ p.pose[:3, :3].T
    t = len(n)
    tex = np.stack([tu, tv], axis=-1)  # (T, 3 vertices, 2)
    return {
        "tex0": tex[:, 0],
        "tex_d1": tex[:, 1] - tex[:, 0],
        "tex_d2": tex[:, 2] - tex[:, 0],
        "normal0": normals[:, 0],
        "normal_d1": normals[:, 1] - normals[:, 0],
        "normal_d2": normals[:, 2] - normals[:, 0],
        "cell": np.broadcast_to(cell.astype(np.float64), (t, 2)),
        "texels_per_metre": np.full(t, TEX / min(p.scale)),
        "tint": np.broadcast_to(np.asarray(p.tint, np.float64), (t, 3)),
        "emissive": np.full(t, bool(p.emissive)),
        "part": np.full(t, index, np.int32),
    }


def _triangles(per_part: list[dict[str, np.ndarray]]) -> Triangles:
    def cat(key):  # float32, channel-first, contiguous
        return np.ascontiguousarray(np.concatenate([p[key] for p in per_part]).astype(np.float32).T)

    return Triangles(
        Barycentric(cat("tex0"), cat("tex_d1"), cat("tex_d2")),
        Barycentric(cat("normal0"), cat("normal_d1"), cat("normal_d2")),
        cat("cell"),
        cat("texels_per_metre"),
        cat("tint"),
        np.concatenate([p["emissive"] for p in per_part]),
        np.concatenate([p["part"] for p in per_part]),
    )


class SceneRuntime:
    """A scene ready for ray casting at ``image_size = (H, W)`` with intrinsics ``k``.

    ``triangles`` (:class:`Triangles`) and ``atlas`` (:class:`MipAtlas`) are what a hit reads;
    ``dirs (3, H*W)`` the camera-frame ray directions with z = 1 (so the ray parameter of a hit
    is its depth) and ``dir_norm (H*W,)`` their lengths; ``vignette (H, W, 1)``; ``block_rep``,
    ``block_pixels``: each pixel's 2x2 block representative and the representatives (shading is
    shared within a block); ``threads``: open3d threads (0: all).
    """

    def __init__(
        self, spec: SceneSpec, image_size: tuple[int, int], k: np.ndarray, threads: int = 0
    ):
        import open3d as o3d

        self.spec = spec
        self.h, self.w = image_size
        self.threads = threads
        self.atlas = MipAtlas.build(spec.textures)
        verts, tris, per_part = [], [], []
        base = 0
        for i, p in enumerate(spec.parts):
            v, t = _mesh(p.shape)
            local = v * p.size
            verts.append(local @ p.pose[:3, :3].T + p.pose[:3, 3])
            tris.append(t + base)
            base += len(v)
            per_part.append(_part_triangles(p, local[t], self.atlas.cells[p.material], i))
        self.triangles = _triangles(per_part)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(np.concatenate(verts).astype(np.float32)),
            o3d.core.Tensor(np.concatenate(tris).astype(np.uint32)),
        )
        self.k = np.asarray(k, np.float64)
        u, v = np.meshgrid(np.arange(self.w, dtype=np.float64), np.arange(self.h, dtype=np.float64))
        dirs = (
            np.stack(
                [
                    (u - self.k[0, 2]) / self.k[0, 0],
                    (v - self.k[1, 2]) / self.k[1, 1],
                    np.ones_like(u),
                ],
                -1,
            )
            .reshape(-1, 3)
            .astype(np.float32)
        )
        self.dirs = np.ascontiguousarray(dirs.T)
        self.dir_norm = np.linalg.norm(dirs, axis=1)
        r2 = ((u - self.w / 2) ** 2 + (v - self.h / 2) ** 2) / (
            (self.w / 2) ** 2 + (self.h / 2) ** 2
        )
        self.vignette = (1 - spec.sensor.vignette * r2).astype(np.float32)[..., None]
        self.columns = np.arange(self.w, dtype=np.float32)[None, :]
        bank = np.random.default_rng([crc(spec.style), crc(spec.name), self.w, self.h])
        m = NOISE_MARGIN
        self._noise = {
            "rgb": bank.standard_normal((self.h + m, self.w + m, 3), dtype=np.float32),
            "normal": bank.standard_normal((self.h + m, self.w + m), dtype=np.float32),
            "uniform": bank.random((self.h + m, self.w + m), dtype=np.float32),
        }
        vv, uu = np.meshgrid(np.arange(self.h), np.arange(self.w), indexing="ij")
        self.block_rep = ((vv // 2) * 2 * self.w + (uu // 2) * 2).reshape(-1)
        self.block_pixels = np.unique(self.block_rep)

    def noise(self, rng: np.random.Generator, kind: str) -> np.ndarray:
        """An ``(H, W[, 3])`` window of a fixed noise image (``rgb``/``normal``: N(0, 1),
        ``uniform``: U[0, 1)) at an offset drawn from ``rng``, mirrored at random: per-frame
        sensor noise at the cost of a view instead of fresh random numbers."""
        dy, dx, flip = (
            rng.integers(0, NOISE_MARGIN + 1),
            rng.integers(0, NOISE_MARGIN + 1),
            rng.integers(4),
        )
        out = self._noise[kind][dy : dy + self.h, dx : dx + self.w]
        if flip & 1:
            out = out[::-1]
        if flip & 2:
            out = out[:, ::-1]
        return out

    def cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        import open3d as o3d

        out = self.scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)
        return {k: v.numpy() for k, v in out.items()}

    def occluded(self, rays: np.ndarray) -> np.ndarray:
        import open3d as o3d

        if len(rays) == 0:
            return np.zeros(0, bool)
        return self.scene.test_occlusions(
            o3d.core.Tensor(rays), tnear=0.0, tfar=0.999, nthreads=self.threads
        ).numpy()
