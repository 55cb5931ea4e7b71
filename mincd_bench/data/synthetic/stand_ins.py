"""Rooms of the cross-dataset stand-ins: ``rgbdv2-like`` (a table with household objects, the camera
circling it), ``scannet-like`` and ``realsense-like`` (random rooms of seven kinds, one per scene).
"""

from __future__ import annotations

import math

import numpy as np

from mincd_bench.data.synthetic.furniture import (
    bed,
    cabinet,
    chair,
    decorate_walls,
    door,
    monitor,
    plant,
    shelf,
    small_objects,
    sofa,
    table,
    window,
)
from mincd_bench.data.synthetic.layout import Layout, at
from mincd_bench.data.synthetic.pictures import tex_cardboard, tex_door, tex_screen, tex_spines
from mincd_bench.data.synthetic.scene import CameraPath
from mincd_bench.data.synthetic.textures import (
    BOOKS,
    PAINTS,
    WOODS,
    jitter,
    tex_carpet,
    tex_ceiling,
    tex_concrete,
    tex_foliage,
    tex_marble,
    tex_metal,
    tex_plain,
    tex_plaster,
    tex_stripes,
    tex_tartan,
    tex_tiles,
    tex_wallpaper,
    tex_wood,
)


def _random_room(L: Layout, kind: str):
    """Room shell + furniture for a stand-in scene of type ``kind``."""
    r = L.rng
    floors = [
        lambda: L.tex("floor", tex_wood, WOODS[r.integers(len(WOODS))], int(r.integers(4, 9))),
        lambda: L.tex(
            "floor",
            tex_tiles,
            int(r.integers(3, 7)),
            [jitter(r, (160, 150, 140), 0.2)] * 2,
            (100, 100, 100),
            3,
        ),
        lambda: L.tex("floor", tex_carpet, jitter(r, (100, 90, 80), 0.3), None),
    ]
    walls = [
        lambda: L.tex("wall", tex_plaster, PAINTS[r.integers(len(PAINTS))]),
        lambda: L.tex(
            "wall", tex_wallpaper, jitter(r, (200, 190, 170), 0.1), jitter(r, (150, 140, 120), 0.2)
        ),
        lambda: L.tex(
            "wall", tex_stripes, [jitter(r, (210, 200, 190), 0.1), jitter(r, (190, 180, 170), 0.1)]
        ),
    ]
    L.room(
        floors[r.integers(3)](),
        walls[r.integers(3)](),
        L.tex("ceil", tex_ceiling),
        floor_scale=2.0,
        skirting=L.tex("skirt", tex_plain, jitter(r, (200, 200, 200), 0.2)),
    )
    W, D, H = L.size
    n_lights = 1 if W * D < 16 else 2
    for k in range(n_lights):
        L.light(
            W * (k + 1) / (n_lights + 1),
            D / 2,
            0.9 / n_lights + 0.2,
            tuple(jitter(r, (1, 0.95, 0.9), 0.05)),
        )
    wood = L.tex("wood", tex_wood, WOODS[r.integers(len(WOODS))], 3)
    black = L.tex("black", tex_plain, (35, 35, 38))
    spines = L.tex("spines", tex_spines, BOOKS)
    fabric = L.tex(
        "fabric",
        tex_tartan,
        [tuple(jitter(r, c, 0.3)) for c in ((90, 60, 50), (180, 170, 150), (50, 70, 90))],
    )
    if kind == "bedroom":
        p = L.against_wall(1.5, 2.0)
        if p is not None:
            bed(L, p, 1.5, 2.0, fabric, wood)
    if kind in ("living", "lounge"):
        p = L.against_wall(2.0, 0.85)
        if p is not None:
            sofa(L, p, 2.0, fabric)
    if kind in ("office", "classroom"):
        for _ in range(2 if kind == "office" else 4):
            p = L.in_room(1.2, 0.6, clearance=0.6, yaw=float(r.choice([0, math.pi / 2, math.pi])))
            if p is not None:
                table(L, p, 1.2, 0.6, 0.74, wood, black, poi=1.5)
                monitor(
                    L, at(p, 0, -0.1, 0.74), L.unique(tex_screen), black
                ) if kind == "office" else small_objects(L, p, 1.0, 0.5, 0.74, 2)
                chair(L, at(p, 0, 0.55, 0, math.pi), fabric, black)
    if kind == "kitchen":
        p = L.against_wall(min(W, D) - 0.8, 0.6, clearance=0.0)
        if p is not None:
            cabinet(
                L,
                p,
                min(W, D) - 0.8,
                0.6,
                0.88,
                L.tex("cabinet", tex_door, jitter(r, (220, 220, 215), 0.2)),
                L.tex("counter", tex_marble),
                poi=2.0,
            )
            small_objects(L, p, min(W, D) - 1.0, 0.4, 0.915, 5)
    if kind == "bathroom":
        p = L.against_wall(0.8, 0.5)
        if p is not None:
            cabinet(
                L,
                p,
                0.8,
                0.5,
                0.85,
                L.tex("cabinet", tex_door, (235, 235, 235)),
                L.tex("counter", tex_marble),
                poi=2,
            )
            L.cyl(0.2, 0.12, at(p, 0, 0, 0.9), L.tex("white", tex_plain, (245, 245, 245)), 0.3)
        p = L.against_wall(0.7, 1.6)
        if p is not None:
            L.box((0.7, 1.6, 0.55), at(p, z=0.275), L.tex("white", tex_plain, (245, 245, 245)), 0.5)
        L.textures["wall"] = tex_tiles(
            np.random.default_rng(int(r.integers(2**31))),
            8,
            [(240, 240, 240), (200, 220, 230)],
            (160, 160, 160),
            3,
        )
    for _ in range(int(r.integers(1, 3))):
        p = L.against_wall(1.0, 0.35)
        if p is not None:
            shelf(
                L,
                p,
                1.0,
                0.35,
                float(r.uniform(1.2, 2.0)),
                wood,
                spines,
                shelves=int(r.integers(3, 6)),
            )
    p = L.against_wall(0.9, 0.45)
    if p is not None:
        cabinet(L, p, 0.9, 0.45, 0.8, L.tex("door", tex_door, WOODS[r.integers(len(WOODS))]), wood)
        small_objects(L, p, 0.8, 0.35, 0.835, 3)
    for _ in range(int(r.integers(1, 3))):
        p = L.against_wall(0.5, 0.5)
        if p is not None:
            plant(
                L,
                p,
                L.tex("pot", tex_concrete, 130),
                L.tex("leaves", tex_foliage),
                float(r.uniform(0.9, 1.5)),
            )
    for _ in range(int(r.integers(2, 4))):
        p = L.in_room(0.45, 0.35, clearance=0.3)
        if p is not None:
            bh = r.uniform(0.3, 0.5)
            L.box((0.45, 0.35, bh), at(p, z=bh / 2), L.tex("cardboard", tex_cardboard), 0.5)
            L.poi((p @ np.array([0, 0, bh, 1]))[:3], 0.7)
    window(L, 1.2, 1.2, 0.9, L.tex("wframe", tex_plain, (245, 245, 240)))
    door(
        L,
        L.tex("roomdoor", tex_door, jitter(r, (200, 180, 150), 0.2)),
        L.tex("doorframe", tex_plain, (240, 240, 240)),
    )
    decorate_walls(L, int(r.integers(2, 5)), black)


def furnish_rgbdv2(L: Layout):
    """RGB-D Scenes V2: a table (or two) in a room with household objects; the camera circles it."""
    r = L.rng
    _floor_walls = L.tex("wall", tex_plaster, PAINTS[r.integers(len(PAINTS))])
    L.room(
        L.tex("floor", tex_carpet, jitter(r, (120, 110, 100), 0.3), None),
        _floor_walls,
        L.tex("ceil", tex_ceiling),
        skirting=L.tex("skirt", tex_plain, (220, 220, 220)),
    )
    W, D, H = L.size
    L.light(W / 2, D / 2, 1.0, tuple(jitter(r, (1, 0.96, 0.9), 0.04)))
    h = float(r.choice([0.45, 0.75]))
    tw, td = r.uniform(0.9, 1.4), r.uniform(0.6, 0.9)
    p = L.in_room(
        tw,
        td,
        (W / 2 - 0.1, D / 2 - 0.1, W / 2 + 0.1, D / 2 + 0.1),
        yaw=r.uniform(0, math.pi),
        clearance=1.3,
    )
    kind = int(r.integers(3))
    if kind == 0:
        top = L.tex("tabletop", tex_wood, WOODS[r.integers(len(WOODS))], 3)
    elif kind == 1:
        top = L.tex("tabletop", tex_marble)
    else:
        top = L.tex("tabletop", tex_plain, tuple(jitter(r, (220, 215, 205), 0.1)), 0.1)
    table(L, p, tw, td, h, top, L.tex("legs", tex_metal), poi=0)
    small_objects(
        L, p, tw - 0.1, td - 0.1, h, int(r.integers(5, 9)), ("mug", "can", "bowl", "box", "cap")
    )
    L.poi((p @ np.array([0, 0, h + 0.06, 1]))[:3], 10.0)
    fabric = L.tex(
        "fabric",
        tex_tartan,
        [tuple(jitter(r, c, 0.3)) for c in ((90, 60, 50), (180, 170, 150), (50, 70, 90))],
    )
    q = L.against_wall(2.0, 0.85)
    if q is not None:
        sofa(L, q, 2.0, fabric)
    spines = L.tex("spines", tex_spines, BOOKS)
    q = L.against_wall(1.0, 0.35)
    if q is not None:
        shelf(L, q, 1.0, 0.35, 1.6, L.tex("shelf", tex_wood, WOODS[1], 4), spines)
    decorate_walls(L, 3, L.tex("black", tex_plain, (35, 35, 38)))
    door(
        L,
        L.tex("roomdoor", tex_door, (200, 180, 150)),
        L.tex("doorframe", tex_plain, (240, 240, 240)),
    )
    centre = tuple((p @ np.array([0, 0, h + 0.05, 1]))[:3])
    return dict(
        ambient=(0.3, 0.3, 0.3),
        camera=CameraPath(
            mode="orbit",
            centre=centre,
            radius=(1.0, 1.5),
            height=(h + 0.45, h + 0.85),
            speed=0.01,
            look_dist=(0.7, 2.0),
            margin=0.35,
        ),
    )


_ROOM_KINDS = ("bedroom", "living", "office", "kitchen", "bathroom", "lounge", "classroom")


def furnish_scannet(L: Layout):
    kind = _ROOM_KINDS[L.scene_index % len(_ROOM_KINDS)]
    _random_room(L, kind)
    return dict(
        ambient=(0.3, 0.3, 0.3),
        camera=CameraPath(height=(1.2, 1.7), look_dist=(1.0, 3.5), speed=0.013),
    )


def furnish_realsense(L: Layout):
    kind = ("office", "living", "kitchen", "classroom", "bedroom", "lounge", "office")[
        L.scene_index % 7
    ]
    _random_room(L, kind)
    return dict(
        ambient=(0.3, 0.3, 0.3),
        camera=CameraPath(height=(1.1, 1.6), look_dist=(0.7, 2.6), speed=0.011),
    )
