"""`data synth`: render synthetic RGB-D sequences offline, written in the 7-Scenes raw layout.

Scenes come from :mod:`mincd_bench.data.synthetic_styles` (rooms with furniture, textures looked
up from local surface coordinates, so a surface point looks the same in every view). Each frame
is one open3d ``RaycastingScene`` ray per pixel, Lambertian shading from fixed point lights with
ray-traced shadows, mip-mapped texture lookup, optics blur, vignetting and sensor noise; depth is
the ray's z with Kinect-like noise and holes (see :class:`~mincd_bench.data.synthetic_styles.Sensor`).

Layout written (identical to the 7-Scenes release, which the raw reader and ``data prepare`` read)::

    OUT/dataset.json                          provenance ("synthetic": true, generator, seed, ...)
    OUT/<scene>/camera-intrinsics.txt         3x3 K
    OUT/<scene>/TrainSplit.txt, TestSplit.txt lines "sequenceK"
    OUT/<scene>/seq-XX/frame-XXXXXX.color.png 8-bit RGB
    OUT/<scene>/seq-XX/frame-XXXXXX.depth.png uint16 millimetres; no depth = 65535 (7-Scenes-like
                                              styles) or 0 (stand-ins)
    OUT/<scene>/seq-XX/frame-XXXXXX.pose.txt  4x4 camera-to-world, metres; camera x right, y down,
                                              z forward (OpenCV), as in 7-Scenes

Sequences: ``frames`` frames per scene are split over ``sequences`` sequences as evenly as
possible, earlier sequences taking the remainder (100 frames / 3 sequences = 34, 33, 33, so every
sequence holds a full 25-frame fragment). 7-Scenes styles: the last ``max(1, n // 3)`` sequences
are the test split (3 sequences: sequence1-2 train, sequence3 test); stand-ins are test-only.
A frame's pose depends only on (seed, scene, sequence, frame index), so asking for more frames
later extends the sequences and keeps every frame already written.
"""

from __future__ import annotations

import json
import math
import os
import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mincd_bench.atomic import atomic_write_bytes
from mincd_bench.data.synthetic_styles import BOX, CYL, SEVEN_SCENES, STAND_INS, STYLES, TEX, SceneSpec, build_scene
from mincd_bench.errors import InputError
from mincd_bench.processes import one_thread_per_process

GENERATOR = "mincd-bench synthetic renderer (mincd_bench.data.synthetic)"
VERSION = "1.0"  # bump whenever the same seed would render different pixels
IMAGE_SIZE = (640, 480)  # (W, H) of the 7-Scenes release
DATASETS = ("7scenes",) + STAND_INS
STAND_IN_SCENES = tuple(f"S{k}" for k in range(1, 8))
# The pretraining set (`--dataset pretrain`): PRETRAIN_ROOMS rooms of every style (the seven 7-Scenes
# styles and the three stand-ins), scene "<style>-rK". Its rooms are built with scene indices from
# PRETRAIN_INDEX_BASE on (evaluation rooms use 0, stand-ins 0..6) and, through the registry, another
# seed, so no pretraining room is an evaluation room. The last room of each style is the validation
# split (written as that room's test split): the trunk is validated on rooms it never saw.
PRETRAIN = "pretrain"
PRETRAIN_STYLES = SEVEN_SCENES + STAND_INS
PRETRAIN_ROOMS = 5
PRETRAIN_INDEX_BASE = 100
PRETRAIN_SCENES = tuple(f"{style}-r{k}" for style in PRETRAIN_STYLES for k in range(PRETRAIN_ROOMS))
SYNTH_DATASETS = DATASETS + (PRETRAIN,)  # what `data synth --dataset` accepts; `all` = DATASETS
_MIP_LEVELS = 6
_NOISE_MARGIN = 64
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]  # fast, small


def dataset_name(dataset: str) -> str:
    """Name written into ``dataset.json`` and every prepared pair (``synthetic-7scenes``, ...)."""
    return f"synthetic-{dataset}"


def scene_names(dataset: str) -> tuple[str, ...]:
    """Scene names of ``dataset``: the seven 7-Scenes styles, or ``S1``..``S7`` for a stand-in."""
    if dataset == "7scenes":
        return SEVEN_SCENES
    if dataset in STAND_INS:
        return STAND_IN_SCENES
    if dataset == PRETRAIN:
        return PRETRAIN_SCENES
    raise InputError("--dataset", f"expected one of {', '.join(SYNTH_DATASETS + ('all',))}, found {dataset!r}")


def _scene_style(dataset: str, scene: str) -> tuple[str, int]:
    """``(style, scene_index)`` of a scene of a dataset."""
    if dataset == "7scenes":
        return scene, 0
    if dataset == PRETRAIN:
        style, room = scene.rsplit("-r", 1)
        return style, PRETRAIN_INDEX_BASE + int(room)
    return dataset, STAND_IN_SCENES.index(scene)


def intrinsics(dataset: str, scene: str, image_size=IMAGE_SIZE) -> np.ndarray:
    """``(3, 3)`` K of the scene at ``image_size = (W, H)`` (pixel-centre scaling from 640x480)."""
    s = STYLES[_scene_style(dataset, scene)[0]].sensor
    k = np.array([[s.fx, 0, s.cx], [0, s.fy, s.cy], [0, 0, 1]], np.float64)
    if tuple(image_size) != IMAGE_SIZE:
        from mincd_bench.geometry.camera import scale_intrinsics

        k = scale_intrinsics(k, image_size[0] / IMAGE_SIZE[0], image_size[1] / IMAGE_SIZE[1])
    return k


def sequence_sizes(frames: int, sequences: int) -> list[int]:
    """Frames per sequence: as even as possible, earlier sequences take the remainder."""
    return [frames // sequences + (1 if k < frames % sequences else 0) for k in range(sequences)]


def is_pretrain_validation(scene: str) -> bool:
    """The pretraining set's held-out rooms: the last room of each style."""
    return scene.endswith(f"-r{PRETRAIN_ROOMS - 1}")


def splits(dataset: str, sequences: int, scene: str | None = None) -> tuple[list[int], list[int]]:
    """``(train, test)`` 1-based sequence numbers (pretraining set: of ``scene``)."""
    if dataset == PRETRAIN:
        every = list(range(1, sequences + 1))
        return ([], every) if is_pretrain_validation(scene or "") else (every, [])
    if dataset != "7scenes":
        return [], list(range(1, sequences + 1))
    n_test = max(1, sequences // 3)
    return list(range(1, sequences - n_test + 1)), list(range(sequences - n_test + 1, sequences + 1))


def _crc(text: str) -> int:
    return zlib.crc32(text.encode())


# ----------------------------------------------------------------------------------------------
# Geometry of a scene, ready for ray casting
# ----------------------------------------------------------------------------------------------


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
        v = np.concatenate([np.c_[ring, -0.5 * np.ones(n)], np.c_[ring, 0.5 * np.ones(n)], [[0, 0, -0.5], [0, 0, 0.5]]])
        k, k1 = np.arange(n), (np.arange(n) + 1) % n
        tris = np.concatenate([np.c_[k, k1, k1 + n], np.c_[k, k1 + n, k + n],
                               np.c_[np.full(n, 2 * n), k1, k], np.c_[np.full(n, 2 * n + 1), k + n, k1 + n]])
        return v, tris
    lat, lon = 16, 32
    th = np.pi * np.arange(1, lat) / lat
    ph = 2 * np.pi * np.arange(lon) / lon
    ring = 0.5 * np.stack([np.sin(th)[:, None] * np.cos(ph), np.sin(th)[:, None] * np.sin(ph),
                           np.cos(th)[:, None] * np.ones(lon)], -1).reshape(-1, 3)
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


def _atlas_levels(textures: list[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """Mip pyramid of a texture atlas: per level a grid of wrap-padded tiles; ``cells (M, 2)``."""
    n = len(textures)
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    cells = np.array([(k % cols, k // cols) for k in range(n)], np.float32)
    levels = []
    tiles = list(textures)
    for lvl in range(_MIP_LEVELS):
        s = TEX >> lvl
        c = s + 2
        atlas = np.zeros((rows * c, cols * c, 3), np.uint8)
        for k, tile in enumerate(tiles):
            x, y = int(cells[k, 0]) * c, int(cells[k, 1]) * c
            atlas[y:y + c, x:x + c] = np.pad(tile, ((1, 1), (1, 1), (0, 0)), mode="wrap")
        levels.append(atlas)
        tiles = [cv2.resize(t, (s // 2, s // 2), interpolation=cv2.INTER_AREA) for t in tiles]
    return levels, cells


def _triangle_attributes(p, tri_local: np.ndarray, cell) -> np.ndarray:
    """Per-triangle renderer attributes ``(T, 22)`` of part ``p`` (see :class:`SceneRuntime`).

    ``tri_local (T, 3, 3)``: vertex positions in the part frame. Texture coordinates: flat
    faces (boxes, caps, ellipsoid poles) use the two local axes across the face's dominant
    normal axis, signed so that pictures read left to right from the front; curved faces use
    (angle x radius, -z), unwrapped within each triangle.
    """
    half = np.maximum(np.asarray(p.size, np.float64) / 2, 1e-9)
    e1, e2 = tri_local[:, 1] - tri_local[:, 0], tri_local[:, 2] - tri_local[:, 0]
    n = np.cross(e1, e2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    outward = np.sign(np.einsum("ti,ti->t", n, tri_local.mean(1))) + (np.einsum("ti,ti->t", n, tri_local.mean(1)) == 0)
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
        normals = tri_local / half ** 2
        if p.shape == CYL:
            normals[..., 2] = 0
            normals = np.where(flat[:, None, None], n[:, None], normals)
        normals /= np.maximum(np.linalg.norm(normals, axis=2, keepdims=True), 1e-12)
    normals = normals @ p.pose[:3, :3].T
    t = len(n)
    out = np.empty((t, 22))
    tex = np.stack([tu, tv], axis=-1)  # (T, 3 vertices, 2)
    out[:, 0:2], out[:, 2:4], out[:, 4:6] = tex[:, 0], tex[:, 1] - tex[:, 0], tex[:, 2] - tex[:, 0]
    out[:, 6:9] = normals[:, 0]
    out[:, 9:12] = normals[:, 1] - normals[:, 0]
    out[:, 12:15] = normals[:, 2] - normals[:, 0]
    out[:, 15:17] = cell
    out[:, 17] = TEX / min(p.scale)
    out[:, 18:21] = p.tint
    out[:, 21] = float(p.emissive)
    return out


class SceneRuntime:
    """A scene turned into arrays for the renderer, at one image size.

    Everything the renderer needs per pixel is precomputed per triangle, so a pixel only gathers
    its triangle's column of ``tri_attr_t (22, T)`` and interpolates with the hit's barycentric
    coordinates: texture coordinates in tiles (value at vertex 0, deltas to vertices 1 and 2,
    each (u, v)), world vertex normals (3 x 3, same layout; analytic for cylinders and ellipsoids),
    atlas cell (2), texels per metre (1), tint (3), emissive (1). ``tri_part (T,)`` is the part
    of each triangle; ``k`` the intrinsics; ``dirs (H*W, 3)`` camera-frame ray directions with
    z = 1, so the ray parameter of a hit is its depth.
    """

    def __init__(self, spec: SceneSpec, image_size=IMAGE_SIZE, k: np.ndarray | None = None, threads: int = 0):
        import open3d as o3d

        self.spec = spec
        self.w, self.h = image_size
        self.threads = threads
        names = sorted(spec.textures)
        index = {n: i for i, n in enumerate(names)}
        levels, cells = _atlas_levels([spec.textures[n] for n in names])
        # all mip levels side by side in one image, so one remap samples any level per pixel
        self.mip = np.zeros((levels[0].shape[0], sum(lv.shape[1] for lv in levels), 3), np.uint8)
        self.mip_origin = np.zeros((_MIP_LEVELS + 1, 2), np.float32)
        x = 0
        for lvl, lv in enumerate(levels):
            self.mip[:lv.shape[0], x:x + lv.shape[1]] = lv
            self.mip_origin[lvl, 0] = x
            x += lv.shape[1]
        self.mip_origin[-1] = self.mip_origin[-2]
        self.mip_size = np.array([TEX >> min(lvl, _MIP_LEVELS - 1) for lvl in range(_MIP_LEVELS + 1)], np.float32)
        # remap coordinate of texel (0, 0)'s centre in a cell's padded tile, per level
        self.mip_x = self.mip_origin[:, 0] + 0.5
        self.mip_y = self.mip_origin[:, 1] + 0.5

        verts, tris, attrs, owner = [], [], [], []
        base = 0
        for i, p in enumerate(spec.parts):
            v, t = _mesh(p.shape)
            local = v * p.size
            world = local @ p.pose[:3, :3].T + p.pose[:3, 3]
            verts.append(world)
            tris.append(t + base)
            owner.append(np.full(len(t), i, np.int32))
            base += len(v)
            attrs.append(_triangle_attributes(p, local[t], cells[index[p.material]]))
        self.tri_part = np.concatenate(owner)
        self.tri_attr_t = np.ascontiguousarray(np.concatenate(attrs).astype(np.float32).T)  # (22, T)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.concatenate(verts).astype(np.float32)),
                                 o3d.core.Tensor(np.concatenate(tris).astype(np.uint32)))
        self.k = np.asarray(k if k is not None else np.eye(3), np.float64)
        u, v = np.meshgrid(np.arange(self.w, dtype=np.float64), np.arange(self.h, dtype=np.float64))
        self.dirs = np.stack([(u - self.k[0, 2]) / self.k[0, 0], (v - self.k[1, 2]) / self.k[1, 1], np.ones_like(u)],
                             -1).reshape(-1, 3).astype(np.float32)
        self.dirs_t = np.ascontiguousarray(self.dirs.T)
        self.dir_norm = np.linalg.norm(self.dirs, axis=1)
        r2 = ((u - self.w / 2) ** 2 + (v - self.h / 2) ** 2) / ((self.w / 2) ** 2 + (self.h / 2) ** 2)
        self.vignette = (1 - spec.sensor.vignette * r2).astype(np.float32)[..., None]
        self.columns = np.arange(self.w, dtype=np.float32)[None, :]
        bank = np.random.default_rng([_crc(spec.style), _crc(spec.name), self.w, self.h])
        m = _NOISE_MARGIN
        self._noise = {"rgb": bank.standard_normal((self.h + m, self.w + m, 3), dtype=np.float32),
                       "normal": bank.standard_normal((self.h + m, self.w + m), dtype=np.float32),
                       "uniform": bank.random((self.h + m, self.w + m), dtype=np.float32)}
        vv, uu = np.meshgrid(np.arange(self.h), np.arange(self.w), indexing="ij")
        self.block_rep = ((vv // 2) * 2 * self.w + (uu // 2) * 2).reshape(-1)
        self.block_pixels = np.unique(self.block_rep)

    def noise(self, rng: np.random.Generator, kind: str) -> np.ndarray:
        """An ``(H, W[, 3])`` window of a fixed noise image (``rgb``/``normal``: N(0, 1),
        ``uniform``: U[0, 1)) at an offset drawn from ``rng``, mirrored at random: per-frame
        sensor noise at the cost of a view instead of fresh random numbers."""
        dy, dx, flip = rng.integers(0, _NOISE_MARGIN + 1), rng.integers(0, _NOISE_MARGIN + 1), rng.integers(4)
        out = self._noise[kind][dy:dy + self.h, dx:dx + self.w]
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
        return self.scene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=0.999, nthreads=self.threads).numpy()


# ----------------------------------------------------------------------------------------------
# Camera trajectories
# ----------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """A closed smooth camera loop: dense samples of position and look-at target over ``u``."""

    u: np.ndarray        # (N,) spline parameter in [0, 1]
    arclen: np.ndarray   # (N,) metres from u = 0
    pos: object          # CubicSpline u -> (3,) camera centre, world
    target: object       # CubicSpline u -> (3,) look-at point, world
    start: float         # arclength of frame 0
    speed: float         # metres per frame
    phases: np.ndarray   # handheld wobble phases

    def pose(self, frame: int) -> np.ndarray:
        """``(4, 4)`` camera-to-world of frame ``frame`` (x right, y down, z forward)."""
        length = self.arclen[-1]
        s = (self.start + self.speed * frame) % length
        u = float(np.interp(s, self.arclen, self.u))
        def wave(period, phase):  # periodic in the loop length, so nothing jumps where it closes
            k = max(1, round(length / period))
            return np.sin(2 * np.pi * k * s / length + phase)

        p = self.pos(u) + 0.004 * np.array([wave(0.61, self.phases[0]), wave(0.73, self.phases[1]),
                                            wave(0.89, self.phases[2])])
        f = self.target(u) - p
        f /= np.linalg.norm(f)
        x = np.cross(f, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(f, x)
        roll = math.radians(3.0) * wave(2.3, self.phases[3]) + math.radians(1.5) * wave(0.9, self.phases[4])
        c, sn = math.cos(roll), math.sin(roll)
        x, y = c * x + sn * y, -sn * x + c * y
        out = np.eye(4)
        out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, y, f, p
        return out


def _boxes(spec: SceneSpec, walkable: bool) -> np.ndarray:
    """World AABBs ``(M, 6)`` (min xyz, max xyz) of obstacle (or walkable) parts."""
    out = []
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    for p in spec.parts:
        if (p.walkable if walkable else (p.obstacle and not p.walkable)):
            c = (corners * p.size) @ p.pose[:3, :3].T + p.pose[:3, 3]
            out.append(np.concatenate([c.min(0), c.max(0)]))
    return np.array(out).reshape(-1, 6)


def trajectory(spec: SceneSpec, seed: int, sequence: int, tries: int = 200) -> Trajectory:
    """The smooth closed camera loop of sequence ``sequence`` (1-based) of a scene.

    Walk: periodic cubic spline through 7 random free points (kept >= ``margin`` from walls and
    0.3 m from obstacles, at ``height`` above the floor or the stairs under it); the look-at
    target is a spline through points of interest 1-3 m ahead. Orbit: a loop around
    ``camera.centre``. Raises RuntimeError if no collision-free loop is found (a style bug).
    """
    from scipy.interpolate import CubicSpline

    cam = spec.camera
    rng = np.random.default_rng([seed, _crc(spec.style), _crc(spec.name), sequence, 17])
    obstacles = _boxes(spec, walkable=False)
    walk = _boxes(spec, walkable=True)
    room = spec.room
    pois = np.array([p for p, _ in spec.pois]) if spec.pois else np.array([room / 2])
    weights = np.array([w for _, w in spec.pois]) if spec.pois else np.ones(1)

    def ground(xy):
        g = np.zeros(len(xy))
        for b in walk:
            inside = (xy[:, 0] >= b[0]) & (xy[:, 0] <= b[3]) & (xy[:, 1] >= b[1]) & (xy[:, 1] <= b[4])
            g = np.where(inside, np.maximum(g, b[5]), g)
        return g

    def ok(pts, check_height=True):
        m = cam.margin
        good = (pts[:, 0] > m) & (pts[:, 0] < room[0] - m) & (pts[:, 1] > m) & (pts[:, 1] < room[1] - m)
        good &= pts[:, 2] < room[2] - 0.35
        if check_height:
            h = pts[:, 2] - ground(pts[:, :2])
            good &= (h > cam.height[0] - 0.2) & (h < cam.height[1] + 0.2)
        if len(obstacles):
            lo, hi = obstacles[None, :, :3] - 0.3, obstacles[None, :, 3:] + 0.3
            inside = np.all((pts[:, None] > lo) & (pts[:, None] < hi), axis=2)
            good &= ~inside.any(axis=1)
        return good

    n_ctrl = 7
    knots = np.linspace(0, 1, n_ctrl + 1)
    u_dense = np.linspace(0, 1, 1201)
    u_coarse = u_dense[::8]
    orbit = cam.mode == "orbit"

    def loop(points):
        return CubicSpline(knots, np.vstack([points, points[:1]]), bc_type="periodic")

    def new_point(near=None, angle=None):
        """A free control point: anywhere (walk), near ``near`` (repair), or on the orbit ring."""
        for _ in range(30):
            if orbit:
                c = np.asarray(cam.centre)
                rad = rng.uniform(*cam.radius)
                p = np.array([c[0] + rad * math.cos(angle), c[1] + rad * math.sin(angle), rng.uniform(*cam.height)])
            else:
                xy = rng.uniform([0, 0], room[:2]) if near is None else near[:2] + rng.normal(0, 0.4, 2)
                p = np.array([xy[0], xy[1], ground(xy[None])[0] + rng.uniform(*cam.height)])
            if ok(p[None], check_height=not orbit)[0]:
                return p
        return None

    def targets(ctrl):
        if orbit:
            return np.asarray(cam.centre) + np.c_[rng.normal(0, 0.12, (n_ctrl, 2)), rng.normal(0, 0.03, n_ctrl)]
        out = []
        for p in ctrl:
            d = np.linalg.norm(pois - p, axis=1)
            good = (d > cam.look_dist[0]) & (d < cam.look_dist[1])
            w = weights * good if good.any() else weights * (d > cam.look_dist[0] * 0.7)
            if w.sum() <= 0:
                w = np.ones(len(pois))
            out.append(pois[rng.choice(len(pois), p=w / w.sum())] + rng.normal(0, 0.08, 3))
        return np.array(out)

    for _ in range(tries):
        if orbit:
            angles = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n_ctrl) / n_ctrl + rng.normal(0, 0.15, n_ctrl)
            ctrl = [new_point(angle=a) for a in angles]
        else:
            angles = None
            ctrl = [new_point() for _ in range(n_ctrl)]
        if any(p is None for p in ctrl):
            continue
        ctrl = np.array(ctrl)
        if not orbit:
            centre = ctrl.mean(0)
            ctrl = ctrl[np.argsort(np.arctan2(ctrl[:, 1] - centre[1], ctrl[:, 0] - centre[0]))]
        for _repair in range(40):  # move the control points next to blocked stretches of the loop
            bad = ~ok(loop(ctrl)(u_coarse), check_height=not orbit)
            if not bad.any():
                break
            for seg in np.unique((u_coarse[bad] * n_ctrl).astype(int) % n_ctrl):
                j = (seg + int(rng.integers(2))) % n_ctrl
                p = new_point(near=ctrl[j], angle=None if angles is None else angles[j])
                if p is not None:
                    ctrl[j] = p
        else:
            continue
        pos = loop(ctrl)
        dense = pos(u_dense)
        if not ok(dense, check_height=not orbit).all():
            continue
        step = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        arclen = np.concatenate([[0.0], np.cumsum(step)])
        for _look in range(20):  # look-at targets for this loop
            target = loop(targets(ctrl))
            look = target(u_dense) - dense
            dist = np.linalg.norm(look, axis=1)
            if dist.min() < 0.6 or np.abs(look[:, 2] / dist).max() > 0.85:
                continue
            fwd = look / dist[:, None]  # rotation per metre of travel: keep the view smooth
            turn = np.arccos(np.clip(np.sum(fwd[1:] * fwd[:-1], axis=1), -1, 1))
            if (turn / np.maximum(step, 1e-9)).max() > math.radians(120):
                continue
            return Trajectory(u_dense, arclen, pos, target, float(rng.uniform(0, arclen[-1])),
                              float(cam.speed * rng.uniform(0.85, 1.15)), rng.uniform(0, 2 * np.pi, 5))
    raise RuntimeError(f"no collision-free camera loop for scene {spec.name} (style {spec.style})")


# ----------------------------------------------------------------------------------------------
# Rendering one frame
# ----------------------------------------------------------------------------------------------


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _shading(rt: SceneRuntime, pts, normals, part, z, lit) -> np.ndarray:
    """Light reaching each pixel's surface, ``(3, N)``: ambient + Lambertian point lights with
    ray-traced shadows; ``pts``, ``normals`` are ``(3, N)``; pixels not ``lit`` get 0.

    Shading is smooth on a surface, so it is computed for one pixel per 2x2 block and copied to
    the block's pixels that lie on the same part at the same depth (3 %); every other pixel is
    shaded on its own.
    """
    rep = rt.block_rep
    same = lit & lit[rep] & (part == part[rep]) & (np.abs(z - z[rep]) < 0.03 * z)
    need = lit & ~same
    need[rt.block_pixels[lit[rt.block_pixels]]] = True
    idx = np.nonzero(need)[0]
    p, n = pts[:, idx], normals[:, idx]
    sub = np.repeat(rt.spec.ambient.astype(np.float32)[:, None], len(idx), axis=1)
    for lpos, lcol, shadows in rt.spec.lights:
        to_light = lpos.astype(np.float32)[:, None] - p
        dist = np.sqrt(_dot(to_light, to_light))
        ndl = _dot(n, to_light) / np.maximum(dist, 1e-6)
        on = ndl > 0
        if shadows:
            k = np.nonzero(on)[0]
            rays = np.empty((len(k), 6), np.float32)
            rays[:, :3] = (p[:, k] + 2e-3 * n[:, k]).T
            rays[:, 3:] = to_light[:, k].T
            on[k] = ~rt.occluded(rays)
        gain = np.where(on, ndl / (1 + (dist / 2.5) ** 2), 0).astype(np.float32)
        sub += lcol.astype(np.float32)[:, None] * gain
    shade = np.zeros((3, len(z)), np.float32)
    shade[:, idx] = sub
    copy = np.nonzero(same & ~need)[0]
    shade[:, copy] = shade[:, rep[copy]]
    return shade


def render(rt: SceneRuntime, camera_to_world: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Renders one frame -> ``(rgb (H, W, 3) uint8, depth (H, W) uint16 mm, invalid = sensor.invalid)``.

    Per-pixel arrays are channel-first ``(C, N)`` (N = H * W) so that every operation runs on
    contiguous rows.
    """
    spec, sensor = rt.spec, rt.spec.sensor
    h, w = rt.h, rt.w
    rot = camera_to_world[:3, :3].astype(np.float32)
    origin = camera_to_world[:3, 3].astype(np.float32)
    dirs = rot[:, :1] * rt.dirs_t[0] + rot[:, 1:2] * rt.dirs_t[1] + rot[:, 2:3]  # (3, N) = R d, d_z = 1
    rays = np.empty((h * w, 6), np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs.T
    hit = rt.cast(rays)
    z = hit["t_hit"]
    good = np.isfinite(z)
    z = np.where(good, z, 0).astype(np.float32)
    tri = np.where(good, hit["primitive_ids"], 0).astype(np.int64)
    part = rt.tri_part[tri]
    attr = np.take(rt.tri_attr_t, tri, axis=1)  # (22, N)
    uvs = hit["primitive_uvs"].T
    bu, bv = uvs[0], uvs[1]
    pts = origin[:, None] + dirs * z

    def interp(c, k):  # value at vertex 0 + u * delta_1 + v * delta_2, for k rows from c
        return attr[c:c + k] + bu * attr[c + k:c + 2 * k] + bv * attr[c + 2 * k:c + 3 * k]

    tex = interp(0, 2)
    normal = interp(6, 3)
    facing = _dot(normal, dirs)
    normal *= np.where(facing > 0, np.float32(-1), np.float32(1))
    cos = np.abs(facing) / rt.dir_norm

    # texture: trilinear mip-mapping, level from the pixel footprint on the surface in texels
    footprint = z / (rt.k[0, 0] * np.maximum(cos, 0.3)) * attr[17]
    level = np.clip(np.log2(np.maximum(footprint, 1e-6)), 0, _MIP_LEVELS - 1 - 1e-3).astype(np.float32)
    lo = level.astype(np.int32)
    frac = (level - lo)[:, None]
    np.mod(tex, 1.0, out=tex)
    albedo = None
    for lvl in (lo, lo + 1):  # the two nearest levels, one remap each (all levels share one image)
        size = rt.mip_size[lvl]
        mx = rt.mip_x[lvl] + attr[15] * (size + 2) + tex[0] * size
        my = rt.mip_y[lvl] + attr[16] * (size + 2) + tex[1] * size
        sample = cv2.remap(rt.mip, mx.reshape(h, w), my.reshape(h, w), cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
        albedo = sample * (1 - frac) if albedo is None else albedo + sample * frac
    albedo *= attr[18:21].T * np.float32(1 / 255.0)
    emissive = attr[21] > 0.5

    shade = _shading(rt, pts, normal, part, z, good & ~emissive)
    np.power(shade, np.float32(1 / 2.2), out=shade)
    shade[:, emissive] = 1.0
    color = albedo * shade.T
    color *= (spec.exposure * 255.0) * np.asarray(spec.white_balance, np.float32)
    color = color.reshape(h, w, 3) * rt.vignette
    if sensor.blur_sigma > 0:
        color = cv2.GaussianBlur(color, (0, 0), sensor.blur_sigma)
    color += rt.noise(rng, "rgb") * sensor.color_noise
    color += 0.5
    rgb = np.clip(color, 0, 255, out=color).astype(np.uint8)

    # depth: holes, noise, millimetres
    zi = z.reshape(h, w)
    valid = good.reshape(h, w) & (zi >= sensor.min_depth) & (zi <= sensor.max_depth)
    valid &= cos.reshape(h, w) > math.cos(math.radians(sensor.grazing_deg))
    jump = np.zeros((h, w), bool)
    dz = np.abs(np.diff(zi, axis=1)) > sensor.edge_rel * np.minimum(zi[:, 1:], zi[:, :-1])
    jump[:, 1:] |= dz
    jump[:, :-1] |= dz
    dz = np.abs(np.diff(zi, axis=0)) > sensor.edge_rel * np.minimum(zi[1:], zi[:-1])
    jump[1:] |= dz
    jump[:-1] |= dz
    valid &= ~jump
    if sensor.baseline > 0:  # projector to the right: shadowed if a nearer surface blocks it
        c = sensor.baseline * rt.k[0, 0]
        g = np.where(zi > 0, c / np.maximum(zi, 1e-6), 0) - rt.columns
        ahead = np.maximum.accumulate(g[:, ::-1], axis=1)[:, ::-1]
        ahead = np.concatenate([ahead[:, 1:], np.full((h, 1), -np.inf, np.float32)], axis=1)
        valid &= ~(ahead > g + 1.0)
    if sensor.blob_frac > 0:  # irregular blobs: two octaves of smooth noise, thresholded
        field = cv2.resize(rng.standard_normal((h // 40 + 2, w // 40 + 2)).astype(np.float32), (w, h),
                           interpolation=cv2.INTER_CUBIC)
        field += 0.5 * cv2.resize(rng.standard_normal((h // 10 + 2, w // 10 + 2)).astype(np.float32), (w, h),
                                  interpolation=cv2.INTER_CUBIC)
        thr = np.quantile(field[::4, ::4], 1 - sensor.blob_frac)
        valid &= field <= thr
    valid &= rt.noise(rng, "uniform") >= sensor.speckle
    dark = (albedo.mean(1) < 0.06).reshape(h, w)  # IR-absorbing (very dark) surfaces
    valid &= ~(dark & (rt.noise(rng, "uniform") < sensor.dark_drop))
    sigma = sensor.noise_mult * (0.0012 + 0.0019 * (zi - 0.4) ** 2)
    noisy = zi + sigma * rt.noise(rng, "normal")
    valid &= (noisy >= sensor.min_depth) & (noisy <= sensor.max_depth)
    mm = np.clip(np.rint(noisy * 1000.0), 1, 65534).astype(np.uint16)
    depth = np.where(valid, mm, np.uint16(sensor.invalid)).astype(np.uint16)
    return rgb, depth


# ----------------------------------------------------------------------------------------------
# Writing the dataset
# ----------------------------------------------------------------------------------------------


def format_matrix(m: np.ndarray) -> str:
    """Rows of tab-separated ``%.7e`` values, the 7-Scenes text format of poses."""
    return "".join("\t".join(f"{v:.7e}" for v in row) + "\t\n" for row in np.asarray(m, np.float64))


def frame_paths(seq_dir: Path, frame: int) -> tuple[Path, Path, Path]:
    stem = seq_dir / f"frame-{frame:06d}"
    return Path(f"{stem}.color.png"), Path(f"{stem}.depth.png"), Path(f"{stem}.pose.txt")


def _frame_done(seq_dir: Path, frame: int) -> bool:
    return all(p.is_file() for p in frame_paths(seq_dir, frame))


@dataclass(frozen=True)
class _Job:
    root: str
    dataset: str
    scene: str
    seed: int
    image_size: tuple[int, int]
    sequence: int
    frames: tuple[int, ...]


_RUNTIMES: OrderedDict = OrderedDict()
_THREADS = 0


def _runtime(dataset, scene, seed, image_size):
    key = (dataset, scene, seed, tuple(image_size))
    if key not in _RUNTIMES:
        style, index = _scene_style(dataset, scene)
        spec = build_scene(style, seed, scene, index)
        _RUNTIMES[key] = (SceneRuntime(spec, image_size, intrinsics(dataset, scene, image_size), _THREADS), {})
        while len(_RUNTIMES) > 2:
            _RUNTIMES.popitem(last=False)
    _RUNTIMES.move_to_end(key)
    return _RUNTIMES[key]


def _run_job(job: _Job, on_frame=None) -> int:
    """Renders and writes the missing frames of a job; ``on_frame(wrote)`` after each frame."""
    rt, paths = _runtime(job.dataset, job.scene, job.seed, job.image_size)
    if job.sequence not in paths:
        paths[job.sequence] = trajectory(rt.spec, job.seed, job.sequence)
    traj = paths[job.sequence]
    seq_dir = Path(job.root) / job.scene / f"seq-{job.sequence:02d}"
    seq_dir.mkdir(parents=True, exist_ok=True)
    done = 0
    for frame in job.frames:
        wrote = not _frame_done(seq_dir, frame)
        if wrote:
            pose = traj.pose(frame)
            rng = np.random.default_rng([job.seed, _crc(job.dataset), _crc(job.scene), job.sequence, frame])
            rgb, depth = render(rt, pose, rng)
            color_path, depth_path, pose_path = frame_paths(seq_dir, frame)
            atomic_write_bytes(color_path, cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                                   _PNG)[1].tobytes())
            atomic_write_bytes(depth_path, cv2.imencode(".png", depth, _PNG)[1].tobytes())
            atomic_write_bytes(pose_path, format_matrix(pose).encode())  # last: a frame with a pose is complete
            done += 1
        if on_frame is not None:
            on_frame(wrote)
    return done


def _worker_main(jobs, cursor, queue, from_back: bool) -> None:
    """Worker process: takes jobs from one end of the list (the other worker takes the other
    end), so each worker stays on few scenes and builds each of them once."""
    import traceback

    global _THREADS
    _THREADS = 1
    cv2.setNumThreads(1)
    try:
        while True:
            with cursor.get_lock():
                if cursor[0] > cursor[1]:
                    break
                if from_back:
                    i = cursor[1]
                    cursor[1] -= 1
                else:
                    i = cursor[0]
                    cursor[0] += 1
            _run_job(jobs[i], lambda wrote: queue.put(("frame", int(wrote))))
        queue.put(("done", 0))
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises
        queue.put(("error", traceback.format_exc()))


def _run_parallel(jobs: list[_Job], workers: int, advance) -> int:
    """Runs ``jobs`` in ``workers`` spawned processes; ``advance(wrote)`` per frame; returns frames written."""
    import multiprocessing as mp
    import queue as queue_mod

    ctx = mp.get_context("spawn")
    cursor = ctx.Array("i", [0, len(jobs) - 1])
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker_main, args=(jobs, cursor, queue, k % 2 == 1), daemon=True)
             for k in range(workers)]
    with one_thread_per_process():
        for proc in procs:
            proc.start()
    written, finished = 0, 0
    try:
        while finished < workers:
            try:
                kind, value = queue.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [p for p in procs if not p.is_alive() and p.exitcode not in (0, None)]
                if dead:
                    raise RuntimeError(f"synth worker exited with code {dead[0].exitcode}") from None
                continue
            if kind == "frame":
                written += value
                advance(value)
            elif kind == "done":
                finished += 1
            else:
                raise RuntimeError(f"synth worker failed:\n{value}")
    finally:
        for proc in procs:
            if proc.is_alive() and finished < workers:
                proc.terminate()
            proc.join()
    return written


def _check_args(dataset, scenes, frames, sequences):
    if dataset not in SYNTH_DATASETS:
        raise InputError("--dataset", f"expected one of {', '.join(SYNTH_DATASETS + ('all',))}, found {dataset!r}")
    valid = scene_names(dataset)
    scenes = list(valid) if scenes is None else list(scenes)
    bad = [s for s in scenes if s not in valid]
    if bad or not scenes:
        raise InputError("--scenes", f"expected scene names of {dataset} from {', '.join(valid)}, found {bad or 'none'}")
    if int(frames) < 1:
        raise InputError("--frames", f"expected a positive number of frames per scene, found {frames}")
    n_seq = (min(3, int(frames)) if dataset == "7scenes" else 1) if sequences is None else int(sequences)
    if n_seq < 1 or n_seq > int(frames):
        raise InputError("--sequences", f"expected 1 <= sequences <= frames ({frames}), found {n_seq}")
    return list(dict.fromkeys(scenes)), int(frames), n_seq


def _read_manifest(root: Path, seed: int, image_size, dataset: str) -> dict:
    path = root / "dataset.json"
    if not path.is_file():
        return {}
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(path, f"expected a dataset.json written by data synth: {err}") from None
    mine = {"generator": GENERATOR, "version": VERSION, "seed": seed, "image_size": list(image_size),
            "dataset": dataset_name(dataset)}
    diff = {k: old.get(k) for k, v in mine.items() if old.get(k) != v}
    if diff:
        raise InputError(root, "expected an empty folder or one synthesised with the same settings "
                               f"({', '.join(f'{k}={v!r}' for k, v in mine.items() if k in diff)}); it holds "
                               f"{', '.join(f'{k}={v!r}' for k, v in diff.items())} - choose another --out or delete it")
    return old


def _prune(scene_dir: Path, sizes: list[int]) -> None:
    """Removes frames (and sequences) of an earlier, longer run of the same scene."""
    for seq_dir in scene_dir.glob("seq-*"):
        try:
            k = int(seq_dir.name[4:])
        except ValueError:
            continue
        keep = sizes[k - 1] if 1 <= k <= len(sizes) else 0
        for f in seq_dir.glob("frame-*.*"):
            try:
                idx = int(f.name[6:12])
            except ValueError:
                continue
            if idx >= keep and f.name.endswith((".color.png", ".depth.png", ".pose.txt")):
                f.unlink()
        if keep == 0 and not any(seq_dir.iterdir()):
            seq_dir.rmdir()


def _chunks(frames: list[int], size: int) -> list[tuple[int, ...]]:
    """Consecutive runs of at most ``size`` frames: one sequence is shared by both workers."""
    return [tuple(frames[i:i + size]) for i in range(0, len(frames), size)]


JOB_FRAMES = 25  # frames per render job: a single sequence still keeps two workers busy


def _synthesize_one(root: Path, dataset: str, scenes, frames, sequences, seed, progress, image_size, workers,
                    only=None) -> dict:
    start = time.time()
    scenes, frames, n_seq = _check_args(dataset, scenes, frames, sequences)
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise InputError(root, "expected a folder for the synthetic dataset, found a file")
    old = _read_manifest(root, seed, image_size, dataset)
    root.mkdir(parents=True, exist_ok=True)
    sizes = sequence_sizes(frames, n_seq)
    scene_info = dict(old.get("scenes", {}))
    jobs, skipped = [], 0
    for scene in scenes:
        train, test = splits(dataset, n_seq, scene)
        scene_dir = root / scene
        scene_dir.mkdir(exist_ok=True)
        k = intrinsics(dataset, scene, image_size)
        atomic_write_bytes(scene_dir / "camera-intrinsics.txt", format_matrix(k).encode())
        atomic_write_bytes(scene_dir / "TrainSplit.txt", "".join(f"sequence{i}\n" for i in train).encode())
        atomic_write_bytes(scene_dir / "TestSplit.txt", "".join(f"sequence{i}\n" for i in test).encode())
        _prune(scene_dir, sizes)
        style, _ = _scene_style(dataset, scene)
        sensor = STYLES[style].sensor
        scene_info[scene] = {"style": style, "frames": frames,
                             "sequences": {f"seq-{i + 1:02d}": n for i, n in enumerate(sizes)},
                             "train": [f"sequence{i}" for i in train], "test": [f"sequence{i}" for i in test],
                             "intrinsics": k.tolist(), "depth_invalid": sensor.invalid, "max_depth": sensor.max_depth}
        for seq, n in enumerate(sizes, start=1):
            if only is not None and (scene, seq) not in only:
                continue
            seq_dir = scene_dir / f"seq-{seq:02d}"
            todo = [f for f in range(n) if not _frame_done(seq_dir, f)]
            skipped += n - len(todo)
            jobs += [_Job(str(root), dataset, scene, seed, tuple(image_size), seq, chunk)
                     for chunk in _chunks(todo, JOB_FRAMES)]
    manifest = {
        "generator": GENERATOR, "version": VERSION, "dataset": dataset_name(dataset), "name": dataset_name(dataset),
        "synthetic": True, "overlap_threshold": 0.3 if dataset == "rgbdv2-like" else 0.5,
        "note": "Rendered by mincd-bench; a synthetic stand-in, not the real dataset it is named after.",
        "seed": seed, "styles": sorted({v["style"] for v in scene_info.values()}), "image_size": list(image_size),
        "frames": frames, "depth_scale": 1000.0, "camera_convention": "camera-to-world, x right, y down, z forward",
        "scenes": dict(sorted(scene_info.items())), "complete": False,
    }
    manifest["intrinsics"] = scene_info[scenes[0]]["intrinsics"]
    atomic_write_bytes(root / "dataset.json", json.dumps(manifest, indent=2).encode())

    total = sum(len(j.frames) for j in jobs)
    written = 0
    n_workers = max(1, min(workers if workers is not None else 2, os.cpu_count() or 1, len(jobs)))
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    bar = Progress(TextColumn(f"synth {dataset_name(dataset)}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   TimeRemainingColumn(), disable=not progress, transient=False)
    with bar:
        task = bar.add_task("frames", total=total)
        if n_workers == 1:
            for job in jobs:
                written += _run_job(job, lambda wrote: bar.advance(task, 1))
        else:
            written = _run_parallel(jobs, n_workers, lambda wrote: bar.advance(task, 1))
    manifest["complete"] = only is None  # a subset of the sequences: a later call renders the rest
    atomic_write_bytes(root / "dataset.json", json.dumps(manifest, indent=2).encode())
    return {"dataset": dataset_name(dataset), "root": str(root), "frames": {s: frames for s in scenes},
            "sequences": sizes, "rendered": written, "skipped": skipped, "wall_s": round(time.time() - start, 2)}


def synthesize(out: Path, dataset: str = "7scenes", scenes: list[str] | None = None, frames: int = 100,
               sequences: int | None = None, seed: int = 0, progress: bool = True, *,
               only: set[tuple[str, int]] | None = None,
               _image_size: tuple[int, int] = IMAGE_SIZE, _workers: int | None = None) -> dict:
    """Renders a synthetic dataset in the 7-Scenes raw layout under ``out``; resumable.

    Args:
        out: dataset root (holds ``dataset.json`` and one folder per scene); for
            ``dataset="all"`` the parent of ``synthetic-<name>`` roots, one per dataset.
        dataset: ``7scenes`` (styles chess, fire, heads, office, pumpkin, kitchen, stairs),
            ``rgbdv2-like``, ``scannet-like``, ``realsense-like`` (scenes S1..S7) or ``all``.
        scenes: subset of the dataset's scene names (default: all).
        frames: frames per scene, split over the sequences (see the module docstring).
        sequences: sequences per scene (default 3 for 7scenes: 2 train + 1 test; 1 for stand-ins).
        seed: everything (scenes, trajectories, noise) is a function of it; same seed, same bytes.
        progress: show a progress bar.
        only: render only these ``(scene, sequence number)`` (1-based) of the layout; the layout
            (split files, ``dataset.json``) is written whole, ``"complete": false``.
        _image_size: ``(W, H)``; tests only (the 7-Scenes layout is 640x480).
        _workers: processes (default 2; 1 renders in this process).

    Returns:
        ``{"dataset", "root", "frames" {scene: n}, "sequences" [sizes], "rendered", "skipped",
        "wall_s"}``; for ``all``: ``{"datasets": {name: that}, "wall_s"}``. Frames already on
        disk are skipped, so an interrupted run resumes.
    """
    if dataset == "all":
        if scenes:
            raise InputError("--scenes", "expected no scene list with --dataset all (scene names differ per dataset)")
        start = time.time()
        parts = {d: _synthesize_one(Path(out) / dataset_name(d), d, None, frames, sequences, seed, progress,
                                    _image_size, _workers) for d in DATASETS}
        return {"datasets": parts, "wall_s": round(time.time() - start, 2)}
    return _synthesize_one(Path(out), dataset, scenes, frames, sequences, seed, progress, _image_size, _workers,
                           None if only is None else set(only))
