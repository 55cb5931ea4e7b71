"""Placing things in a room: :class:`Layout` collects parts, textures, lights and points of interest
while a style furnishes it, and finds free floor and wall space; poses are built with
:func:`yaw_pose` and :func:`at`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from mincd_bench.data.synthetic.scene import BOX, CYL, SPHERE, Part, SceneSpec
from mincd_bench.data.synthetic.seeds import crc
from mincd_bench.data.synthetic.textures import tex_lamp


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float64)


def yaw_pose(yaw: float = 0.0, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = _rot_z(yaw)
    out[:3, 3] = xyz
    return out


def at(obj: np.ndarray, x=0.0, y=0.0, z=0.0, yaw=0.0) -> np.ndarray:
    """Pose of a part at ``(x, y, z)`` (and extra yaw) in the frame of object pose ``obj``."""
    return obj @ yaw_pose(yaw, (x, y, z))


class Layout:
    """Collects parts, textures and points of interest while a style furnishes a room.

    Objects use a local frame with its origin on the floor at the centre of their footprint,
    local x along their width, local +y towards their front.
    """

    def __init__(self, rng: np.random.Generator, size):
        self.rng = rng
        self.size = np.asarray(size, np.float64)
        self.parts: list[Part] = []
        self.textures: dict[str, np.ndarray] = {}
        self.pois: list[tuple[np.ndarray, float]] = []
        self.footprints: list[tuple[float, float, float, float]] = []
        self.wall_items: list[tuple[int, float, float, float, float]] = []
        self.lights: list[tuple[np.ndarray, np.ndarray, bool]] = []
        self.scene_index = 0
        self._unique = 0

    # textures
    def tex(self, name: str, fn: Callable, *args, **kwargs) -> str:
        """Registers texture ``name`` (made once, from its own seeded generator) and returns it."""
        if name not in self.textures:
            sub = np.random.default_rng([int(self.rng.integers(2**31)), crc(name)])
            self.textures[name] = fn(sub, *args, **kwargs)
        return name

    def unique(self, fn: Callable, *args) -> str:
        self._unique += 1
        return self.tex(f"unique{self._unique}_{fn.__name__}", fn, *args)

    # parts
    def add(
        self,
        shape: int,
        size,
        pose: np.ndarray,
        material: str,
        scale=(1.0, 1.0),
        fitted=False,
        tint=(1.0, 1.0, 1.0),
        **flags,
    ) -> Part:
        size = np.asarray(size, np.float64)
        if isinstance(scale, (int, float)):
            scale = (float(scale), float(scale))
        if fitted:  # one tile exactly covers the front/side face
            offset = (0.5, 0.5)
            if shape == CYL:
                scale = (math.pi * size[0], size[2])
        else:
            offset = tuple(self.rng.random(2))
            if shape != BOX:  # an integer number of tiles around, so the seam does not show
                circ = math.pi * size[0]
                scale = (circ / max(1, round(circ / scale[0])), scale[1])
        part = Part(shape, size, pose, material, tuple(scale), offset, tuple(tint), **flags)
        self.parts.append(part)
        return part

    def box(self, size, pose, material, scale=1.0, **kw):
        return self.add(BOX, size, pose, material, scale, **kw)

    def cyl(self, radius, height, pose, material, scale=0.5, **kw):
        return self.add(CYL, (2 * radius, 2 * radius, height), pose, material, scale, **kw)

    def sphere(self, size, pose, material, scale=0.5, **kw):
        return self.add(SPHERE, size, pose, material, scale, **kw)

    def fill(self, position, colour):
        """A fill light without shadows (cheaper: no shadow rays)."""
        self.lights.append(
            (np.asarray(position, np.float64), np.asarray(colour, np.float64), False)
        )

    def poi(self, point, weight=1.0):
        self.pois.append((np.asarray(point, np.float64), float(weight)))

    def light(self, x, y, intensity=1.0, colour=(1.0, 1.0, 1.0), lamp=True, shadows=True):
        """Ceiling light at ``(x, y)`` with an emissive lamp panel above it."""
        h = self.size[2]
        self.lights.append(
            (np.array([x, y, h - 0.18]), np.asarray(colour, np.float64) * intensity, shadows)
        )
        if lamp:
            self.box(
                (0.6, 0.6, 0.04),
                yaw_pose(0, (x, y, h - 0.02)),
                self.tex("lamp", tex_lamp),
                0.6,
                fitted=True,
                emissive=True,
                obstacle=False,
            )

    # room
    def room(
        self,
        floor: str,
        walls,
        ceiling: str,
        floor_scale=2.0,
        wall_scale=2.0,
        ceiling_scale=1.2,
        skirting: str | None = None,
    ):
        """Floor, ceiling and four walls (``walls``: one texture or one per wall y=0, x=W, y=D,
        x=0)."""
        w, d, h = self.size
        t = 0.2
        self.box(
            (w + 2 * t, d + 2 * t, t),
            yaw_pose(0, (w / 2, d / 2, -t / 2)),
            floor,
            floor_scale,
            obstacle=False,
        )
        self.box(
            (w + 2 * t, d + 2 * t, t),
            yaw_pose(0, (w / 2, d / 2, h + t / 2)),
            ceiling,
            ceiling_scale,
            obstacle=False,
        )
        walls = [walls] * 4 if isinstance(walls, str) else list(walls)
        geo = [
            ((w + 2 * t, t, h), (w / 2, -t / 2, h / 2)),
            ((t, d + 2 * t, h), (w + t / 2, d / 2, h / 2)),
            ((w + 2 * t, t, h), (w / 2, d + t / 2, h / 2)),
            ((t, d + 2 * t, h), (-t / 2, d / 2, h / 2)),
        ]
        for (size, centre), tex in zip(geo, walls, strict=False):
            self.box(size, yaw_pose(0, centre), tex, wall_scale, obstacle=False)
        if skirting:
            for wall in range(4):
                length = w if wall % 2 == 0 else d
                self.box(
                    (length, 0.02, 0.09),
                    at(self.wall_frame(wall, length / 2, 0.01), z=0.045),
                    skirting,
                    0.5,
                    obstacle=False,
                )

    def wall_frame(self, wall: int, s: float, off: float) -> np.ndarray:
        """Pose on wall ``wall`` (0: y=0, 1: x=W, 2: y=D, 3: x=0) at ``s`` metres along it
        (counter-clockwise) and ``off`` metres out from it, local +y facing into the room."""
        w, d, _ = self.size
        if wall == 0:
            return yaw_pose(0.0, (s, off, 0))
        if wall == 1:
            return yaw_pose(math.pi / 2, (w - off, s, 0))
        if wall == 2:
            return yaw_pose(math.pi, (w - s, d - off, 0))
        return yaw_pose(-math.pi / 2, (off, d - s, 0))

    def _footprint(self, pose, w, d):
        corners = (
            np.array([[sx * w / 2, sy * d / 2, 0, 1] for sx in (-1, 1) for sy in (-1, 1)]) @ pose.T
        )
        return (corners[:, 0].min(), corners[:, 1].min(), corners[:, 0].max(), corners[:, 1].max())

    def _free(self, fp, clearance):
        w, d, _ = self.size
        if fp[0] < -1e-6 or fp[1] < -1e-6 or fp[2] > w + 1e-6 or fp[3] > d + 1e-6:
            return False
        for o in self.footprints:
            if (
                fp[0] < o[2] + clearance
                and o[0] < fp[2] + clearance
                and fp[1] < o[3] + clearance
                and o[1] < fp[3] + clearance
            ):
                return False
        return True

    def against_wall(self, w, d, wall=None, clearance=0.1, tries=60, gap=0.01) -> np.ndarray | None:
        """A free pose for a ``w x d`` footprint with its back against a wall, or None."""
        for _ in range(tries):
            k = int(self.rng.integers(4)) if wall is None else wall
            length = self.size[0] if k % 2 == 0 else self.size[1]
            if length < w + 0.1:
                continue
            s = self.rng.uniform(w / 2 + 0.05, length - w / 2 - 0.05)
            pose = self.wall_frame(k, s, d / 2 + gap)
            fp = self._footprint(pose, w, d)
            if self._free(fp, clearance):
                self.footprints.append(fp)
                return pose
        return None

    def in_room(self, w, d, region=None, yaw=None, clearance=0.4, tries=80) -> np.ndarray | None:
        """A free pose for a ``w x d`` footprint inside ``region`` = (x0, y0, x1, y1), or None."""
        W, D, _ = self.size
        x0, y0, x1, y1 = region if region is not None else (0.0, 0.0, W, D)
        for _ in range(tries):
            a = self.rng.uniform(0, 2 * math.pi) if yaw is None else yaw
            pose = yaw_pose(a, (self.rng.uniform(x0, x1), self.rng.uniform(y0, y1), 0))
            fp = self._footprint(pose, w, d)
            if self._free(fp, clearance):
                self.footprints.append(fp)
                return pose
        return None

    def on_wall(self, w, h, z0, wall=None, tries=40) -> np.ndarray | None:
        """Pose for a flat wall item ``w x h`` with bottom at ``z0`` (not overlapping other
        items)."""
        for _ in range(tries):
            k = int(self.rng.integers(4)) if wall is None else wall
            length = self.size[0] if k % 2 == 0 else self.size[1]
            if length < w + 0.3:
                continue
            s = self.rng.uniform(w / 2 + 0.1, length - w / 2 - 0.1)
            if any(
                kk == k
                and s - w / 2 < s1 + 0.1
                and s0 - 0.1 < s + w / 2
                and z0 < z1
                and zz0 < z0 + h
                for kk, s0, s1, zz0, z1 in self.wall_items
            ):
                continue
            self.wall_items.append((k, s - w / 2, s + w / 2, z0, z0 + h))
            return self.wall_frame(k, s, 0.0)
        return None

    def finish(
        self, name, style, camera, sensor, ambient, exposure=1.0, white_balance=(1, 1, 1)
    ) -> SceneSpec:
        return SceneSpec(
            name,
            style,
            self.size,
            self.parts,
            self.textures,
            self.lights,
            np.asarray(ambient, np.float64),
            self.pois,
            camera,
            sensor,
            exposure,
            white_balance,
        )
