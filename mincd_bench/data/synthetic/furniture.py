"""Furniture: each function adds one piece (its parts and points of interest) to a :class:`Layout`
at an object pose (origin on the floor at the centre of the footprint, local +y to the front).
"""

from __future__ import annotations

import math

import numpy as np

from mincd_bench.data.synthetic.layout import Layout, at
from mincd_bench.data.synthetic.pictures import tex_label, tex_poster, tex_window
from mincd_bench.data.synthetic.textures import (
    tex_checker,
    tex_metal,
    tex_plain,
    tex_stripes,
    tex_tartan,
)


def table(L: Layout, pose, w, d, h, top: str, legs: str | None = None, top_scale=1.0, poi=1.0):
    legs = legs or top
    t = 0.04
    L.box((w, d, t), at(pose, z=h - t / 2), top, top_scale)
    for sx in (-1, 1):
        for sy in (-1, 1):
            L.box(
                (0.05, 0.05, h - t),
                at(pose, sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), (h - t) / 2),
                legs,
                0.5,
            )
    if poi:
        L.poi((pose @ np.array([0, 0, h, 1]))[:3], poi)


def chair(L: Layout, pose, seat: str, frame: str, h=0.45, w=0.45, back=True):
    L.box((w, w, 0.05), at(pose, z=h), seat, 0.5)
    for sx in (-1, 1):
        for sy in (-1, 1):
            L.box(
                (0.035, 0.035, h),
                at(pose, sx * (w / 2 - 0.03), sy * (w / 2 - 0.03), h / 2),
                frame,
                0.5,
            )
    if back:
        L.box((w, 0.04, 0.45), at(pose, 0, -w / 2 + 0.02, h + 0.25), seat, 0.5)


def shelf(L: Layout, pose, w, d, h, frame: str, spines: str, shelves=4, fill=0.85, poi=1.0):
    """Open bookshelf with books (separate boxes sampling the spine texture at random places)."""
    t = 0.025
    for sx in (-1, 1):
        L.box((t, d, h), at(pose, sx * (w / 2 - t / 2), 0, h / 2), frame, 1.0)
    L.box((w, t, h), at(pose, 0, -d / 2 + t / 2, h / 2), frame, 1.0)
    gap = h / shelves
    rng = L.rng
    for k in range(shelves + 1):
        z = min(k * gap, h - t / 2)
        L.box((w - 2 * t, d - t, t), at(pose, 0, t / 2, z + t / 2 if k == 0 else z), frame, 1.0)
        if k == shelves:
            break
        x = -w / 2 + t
        while x < w / 2 - t - 0.05:
            bw = rng.uniform(0.02, 0.06)
            if rng.random() > fill:
                x += bw * 2
                continue
            bh = min(gap - 0.03, rng.uniform(0.6, 0.95) * gap)
            bd = rng.uniform(0.6, 0.9) * (d - t)
            if x + bw > w / 2 - t:
                break
            L.box(
                (bw, bd, bh),
                at(pose, x + bw / 2, (d - t) / 2 - bd / 2 + t / 2, z + t + bh / 2),
                spines,
                (0.5, 0.5),
                tint=tuple(rng.uniform(0.75, 1.15, 3)),
            )
            x += bw + 0.001
    if poi:
        L.poi((pose @ np.array([0, 0, h * 0.55, 1]))[:3], poi)


def doors_box(L: Layout, size, pose, door: str, doors=None):
    """A box whose front shows ``doors`` whole door tiles side by side (default: ~0.5 m each)."""
    w, _, h = size
    n = doors or max(1, round(w / 0.5))
    L.box(size, pose, door, (w / n, h))
    L.parts[-1].offset = ((0.5 * n) % 1.0, 0.5)


def cabinet(L: Layout, pose, w, d, h, door: str, top: str | None = None, doors=None, poi=0.6):
    doors_box(L, (w, d, h), at(pose, z=h / 2), door, doors)
    if top:
        L.box((w + 0.02, d + 0.03, 0.035), at(pose, 0, 0.015, h + 0.0175), top, 1.0)
    if poi:
        L.poi((pose @ np.array([0, d / 2, h * 0.7, 1]))[:3], poi)


def monitor(L: Layout, pose, screen: str, frame: str, w=0.55, h=0.34):
    L.box((0.2, 0.15, 0.015), at(pose, z=0.0075), frame, 0.5)
    L.box((0.04, 0.03, 0.12), at(pose, 0, -0.03, 0.07), frame, 0.5)
    L.box((w + 0.02, 0.03, h + 0.02), at(pose, 0, 0, 0.12 + h / 2), frame, 0.5)
    L.box((w, 0.005, h), at(pose, 0, 0.017, 0.12 + h / 2), screen, (w, h), fitted=True)


def poster(L: Layout, wall_pose, w, h, z0, tex: str, frame: str | None = None):
    if frame:
        L.box(
            (w + 0.06, 0.02, h + 0.06),
            at(wall_pose, 0, 0.01, z0 + h / 2),
            frame,
            0.5,
            obstacle=False,
        )
    L.box(
        (w, 0.02, h), at(wall_pose, 0, 0.016, z0 + h / 2), tex, (w, h), fitted=True, obstacle=False
    )
    L.poi((wall_pose @ np.array([0, 0.1, z0 + h / 2, 1]))[:3], 0.5)


def plant(L: Layout, pose, pot: str, leaves: str, h=1.0):
    L.cyl(0.16, 0.3, at(pose, z=0.15), pot, 0.5)
    L.sphere((0.55, 0.55, h - 0.2), at(pose, z=0.3 + (h - 0.3) / 2), leaves, 0.4)
    L.poi((pose @ np.array([0, 0, 0.6, 1]))[:3], 0.5)


def sofa(L: Layout, pose, w, fabric: str, d=0.85):
    L.box((w, d, 0.42), at(pose, z=0.21), fabric, 0.8)
    L.box((w, 0.2, 0.45), at(pose, 0, -d / 2 + 0.1, 0.645), fabric, 0.8)
    for sx in (-1, 1):
        L.box((0.18, d, 0.22), at(pose, sx * (w / 2 - 0.09), 0, 0.53), fabric, 0.8)
    L.poi((pose @ np.array([0, 0, 0.5, 1]))[:3], 0.7)


def bed(L: Layout, pose, w, d, cover: str, frame: str):
    L.box((w, d, 0.3), at(pose, z=0.15), frame, 1.0)
    L.box((w - 0.04, d - 0.04, 0.2), at(pose, 0, 0, 0.4), cover, 1.0)
    L.box((w, 0.06, 0.9), at(pose, 0, -d / 2 + 0.03, 0.45), frame, 1.0)
    for sx in (-1, 1):
        L.box(
            (w / 2 - 0.1, 0.35, 0.12),
            at(pose, sx * w / 4, -d / 2 + 0.3, 0.56),
            cover,
            0.5,
            tint=(1.1, 1.1, 1.1),
        )
    L.poi((pose @ np.array([0, 0, 0.5, 1]))[:3], 1.0)


def small_objects(L: Layout, pose, w, d, z, n, kinds=("mug", "can", "bowl", "box", "cap", "ball")):
    """Clutter on a surface at height ``z`` of the ``w x d`` area centred on ``pose``."""
    rng = L.rng
    placed = []
    for _ in range(n * 4):
        if len(placed) >= n:
            break
        kind = kinds[rng.integers(len(kinds))]
        r = {"mug": 0.045, "can": 0.033, "bowl": 0.09, "box": 0.12, "cap": 0.1, "ball": 0.07}[kind]
        x, y = rng.uniform(-w / 2 + r, w / 2 - r), rng.uniform(-d / 2 + r, d / 2 - r)
        if any(math.hypot(x - px, y - py) < r + pr + 0.02 for px, py, pr in placed):
            continue
        placed.append((x, y, r))
        yaw = rng.uniform(0, 2 * math.pi)
        p = at(pose, x, y, z, yaw)
        if kind == "mug":
            L.cyl(0.045, 0.1, at(p, z=0.05), L.unique(tex_label), fitted=True)
            L.box(
                (0.015, 0.03, 0.06),
                at(p, 0.05, 0, 0.05),
                L.tex("mugside", tex_plain, (230, 230, 225)),
                0.2,
            )
        elif kind == "can":
            L.cyl(0.033, 0.12, at(p, z=0.06), L.unique(tex_label), fitted=True)
        elif kind == "bowl":
            L.cyl(
                0.09,
                0.06,
                at(p, z=0.03),
                L.tex("bowl", tex_stripes, [(200, 60, 40), (240, 230, 210)], False),
                0.1,
            )
        elif kind == "box":
            bh = rng.uniform(0.2, 0.32)
            L.box((0.19, 0.07, bh), at(p, z=bh / 2), L.unique(tex_poster), (0.19, bh), fitted=True)
        elif kind == "cap":
            L.sphere(
                (0.2, 0.22, 0.14),
                at(p, z=0.0),
                L.tex("cap", tex_tartan, [(30, 50, 140), (200, 200, 200)]),
                0.2,
            )
        else:
            L.sphere(
                (0.14, 0.14, 0.14),
                at(p, z=0.07),
                L.tex("ball", tex_checker, 4, (240, 240, 240), (30, 30, 30)),
                0.15,
            )
    L.poi((pose @ np.array([0, 0, z + 0.08, 1]))[:3], 1.5)


def decorate_walls(L: Layout, n, frame: str | None, z=(1.0, 1.5), sizes=((0.4, 0.9), (0.4, 0.8))):
    for _ in range(n):
        w, h = L.rng.uniform(*sizes[0]), L.rng.uniform(*sizes[1])
        wp = L.on_wall(w, h, L.rng.uniform(*z))
        if wp is not None:
            poster(L, wp, w, h, L.wall_items[-1][3], L.unique(tex_poster), frame)


def door(L: Layout, tex: str, frame: str, wall=None):
    wp = L.on_wall(0.9, 2.05, 0.0, wall)
    if wp is not None:
        L.box((1.0, 0.04, 2.1), at(wp, 0, 0.01, 1.05), frame, 0.5, obstacle=False)
        L.box(
            (0.9, 0.04, 2.05),
            at(wp, 0, 0.025, 1.025),
            tex,
            (0.9, 2.05),
            fitted=True,
            obstacle=False,
        )
        L.cyl(0.03, 0.12, at(wp, 0.36, 0.07, 1.0), L.tex("metal", tex_metal), 0.2, obstacle=False)


def window(L: Layout, w, h, z0, frame: str, wall=None):
    wp = L.on_wall(w, h, z0, wall)
    if wp is not None:
        L.box((w + 0.1, 0.03, h + 0.1), at(wp, 0, 0.005, z0 + h / 2), frame, 0.5, obstacle=False)
        L.box(
            (w, 0.02, h),
            at(wp, 0, 0.012, z0 + h / 2),
            L.unique(tex_window),
            (w, h),
            fitted=True,
            emissive=True,
            obstacle=False,
        )
