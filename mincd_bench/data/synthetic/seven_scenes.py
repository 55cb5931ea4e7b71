"""The seven 7-Scenes rooms (chess, fire, heads, office, pumpkin, kitchen, stairs), each furnished
after what the real scene shows; a builder returns the style's ambient light, camera path and
colour settings for :meth:`~mincd_bench.data.synthetic.layout.Layout.finish`.
"""

from __future__ import annotations

import math

import numpy as np

from mincd_bench.data.synthetic.furniture import (
    cabinet,
    chair,
    decorate_walls,
    door,
    doors_box,
    monitor,
    plant,
    poster,
    shelf,
    small_objects,
    sofa,
    table,
    window,
)
from mincd_bench.data.synthetic.layout import Layout, at, yaw_pose
from mincd_bench.data.synthetic.pictures import (
    tex_cardboard,
    tex_door,
    tex_keyboard,
    tex_label,
    tex_poster,
    tex_rug,
    tex_screen,
    tex_spines,
    tex_whiteboard,
)
from mincd_bench.data.synthetic.scene import CameraPath
from mincd_bench.data.synthetic.textures import (
    BOOKS,
    WOODS,
    tex_bricks,
    tex_carpet,
    tex_ceiling,
    tex_checker,
    tex_concrete,
    tex_foliage,
    tex_marble,
    tex_metal,
    tex_plain,
    tex_plaster,
    tex_pumpkin,
    tex_skin,
    tex_stripes,
    tex_tartan,
    tex_tiles,
    tex_wallpaper,
    tex_wood,
)


def furnish_chess(L: Layout):
    r = L.rng
    L.room(
        L.tex("floor", tex_wood, WOODS[2]),
        L.tex("wall", tex_plaster, (228, 222, 205)),
        L.tex("ceil", tex_ceiling),
        skirting=L.tex("skirt", tex_plain, (240, 240, 235)),
    )
    W, D, H = L.size
    L.light(W / 2, D / 2, 1.0, (1.0, 0.95, 0.85))
    L.fill(np.array([0.6, 0.6, 2.0]), np.array([0.35, 0.33, 0.3]))
    rug = L.unique(tex_rug, (120, 30, 30), (220, 190, 120), (30, 40, 90))
    L.box(
        (2.0, 1.6, 0.01),
        yaw_pose(0, (W / 2, D / 2, 0.005)),
        rug,
        (2.0, 1.6),
        fitted=True,
        obstacle=False,
    )
    pose = L.in_room(
        1.3, 0.9, (W / 2 - 0.2, D / 2 - 0.2, W / 2 + 0.2, D / 2 + 0.2), yaw=r.uniform(-0.3, 0.3)
    )
    top = L.tex("tabletop", tex_wood, WOODS[3], 3)
    table(L, pose, 1.3, 0.9, 0.76, top, poi=1.0)
    board = L.tex("board", tex_checker, 8, (235, 225, 200), (60, 40, 30))
    L.box((0.5, 0.5, 0.02), at(pose, z=0.77), board, 0.5, fitted=True)
    L.box((0.56, 0.56, 0.015), at(pose, z=0.7675), L.tex("boardframe", tex_wood, WOODS[1], 2), 0.5)
    L.poi((pose @ np.array([0, 0, 0.8, 1]))[:3], 5.0)
    white, black = (
        L.tex("white", tex_plain, (235, 230, 215)),
        L.tex("black", tex_plain, (45, 40, 40)),
    )
    for side, tex in ((-1, white), (1, black)):
        for rank in (0, 1):
            for f in range(8):
                if r.random() < 0.25:
                    continue
                x, y = -0.25 + 0.03125 + f * 0.0625, side * (0.25 - 0.03125 - rank * 0.0625)
                x += r.normal(0, 0.004)
                hh = 0.035 if rank == 1 else r.uniform(0.05, 0.09)
                L.cyl(0.02, hh, at(pose, x, y, 0.78 + hh / 2), tex, 0.2)
                L.sphere((0.032, 0.032, 0.032), at(pose, x, y, 0.78 + hh + 0.012), tex, 0.2)
    seat = L.tex("seat", tex_tartan, [(140, 40, 40), (40, 40, 40), (200, 180, 140)])
    frame = L.tex("chairwood", tex_wood, WOODS[0], 4)
    for dx, dy, yaw in ((0, -0.75, 0.0), (0, 0.75, math.pi)):
        chair(L, at(pose, dx, dy, 0, yaw + r.normal(0, 0.2)), seat, frame)
    spines = L.tex("spines", tex_spines, BOOKS)
    for _ in range(2):
        p = L.against_wall(1.0, 0.35)
        if p is not None:
            shelf(L, p, 1.0, 0.35, 1.9, L.tex("shelfwood", tex_wood, WOODS[1], 4), spines)
    p = L.against_wall(1.2, 0.45)
    if p is not None:
        cabinet(L, p, 1.2, 0.45, 0.8, L.tex("door", tex_door, WOODS[0]), top)
        small_objects(L, at(p, z=0.0), 1.0, 0.35, 0.835, 3, ("mug", "box", "ball"))
    decorate_walls(L, 4, L.tex("frame", tex_plain, (40, 30, 25)))
    p = L.against_wall(0.5, 0.5)
    if p is not None:
        plant(L, p, L.tex("pot", tex_concrete, 120), L.tex("leaves", tex_foliage), 1.2)
    door(
        L,
        L.tex("roomdoor", tex_door, (230, 230, 225)),
        L.tex("doorframe", tex_plain, (245, 245, 240)),
    )
    return dict(
        ambient=(0.28, 0.27, 0.25), camera=CameraPath(height=(1.25, 1.75), look_dist=(0.9, 2.6))
    )


def furnish_fire(L: Layout):
    r = L.rng
    brick = L.tex("brick", tex_bricks, 16, 6, (160, 70, 50))
    paper = L.tex("wallpaper", tex_wallpaper, (120, 140, 110), (200, 190, 140))
    L.room(
        L.tex("floor", tex_carpet, (110, 40, 35), (170, 130, 60)),
        [brick, paper, paper, paper],
        L.tex("ceil", tex_plaster, (235, 230, 220), 0.04),
        skirting=L.tex("skirt", tex_wood, WOODS[3], 2),
    )
    W, D, H = L.size
    L.light(W / 2, D / 2, 0.8, (1.0, 0.8, 0.6))
    # fireplace on wall 0
    fp = L.against_wall(1.7, 0.5, wall=0, clearance=0.05)
    L.box(
        (1.7, 0.5, 1.15), at(fp, z=0.575), L.tex("brickred", tex_bricks, 10, 4, (130, 60, 45)), 1.0
    )
    L.box((0.9, 0.04, 0.7), at(fp, 0, 0.235, 0.4), L.tex("soot", tex_concrete, 35), 0.5)
    for k in range(3):  # logs
        lying = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # axis along x
        L.cyl(
            0.05,
            0.6,
            at(fp, 0, 0.1, 0.12 + 0.09 * k) @ lying,
            L.tex("bark", tex_wood, (90, 60, 40), 12),
            0.3,
        )
    L.box((1.95, 0.6, 0.06), at(fp, 0, 0.05, 1.18), L.tex("mantel", tex_wood, WOODS[3], 3), 1.0)
    small_objects(L, at(fp, 0, 0.05, 0), 1.7, 0.35, 1.21, 4, ("can", "box", "ball", "mug"))
    L.poi((fp @ np.array([0, 0.3, 0.8, 1]))[:3], 4.0)
    L.wall_items.append((0, fp[0, 3] - 0.9, fp[0, 3] + 0.9, 0.0, 1.25))
    wp = L.wall_frame(0, fp[0, 3], 0.0)
    poster(L, wp, 0.9, 0.6, 1.5, L.unique(tex_poster), L.tex("gold", tex_metal, 200))
    L.wall_items.append((0, fp[0, 3] - 0.5, fp[0, 3] + 0.5, 1.5, 2.1))
    fab = L.tex("armchair", tex_tartan, [(60, 80, 50), (150, 140, 90), (90, 40, 30)])
    for sx in (-1, 1):
        p = L.in_room(
            0.9,
            0.85,
            (W / 2 + sx * 1.1 - 0.2, 1.6, W / 2 + sx * 1.1 + 0.2, 2.0),
            yaw=math.pi + sx * 0.5,
        )
        if p is not None:
            sofa(L, p, 0.9, fab)
    p = L.in_room(
        0.9, 0.5, (W / 2 - 0.2, 1.3, W / 2 + 0.2, 1.6), yaw=r.uniform(-0.2, 0.2), clearance=0.15
    )
    if p is not None:
        table(L, p, 0.9, 0.5, 0.45, L.tex("coffeetable", tex_wood, WOODS[1], 3))
        small_objects(L, p, 0.8, 0.4, 0.45, 3, ("mug", "bowl", "box"))
    p = L.against_wall(0.3, 0.3)
    if p is not None:  # extinguisher
        red = L.tex("extinguisher", tex_label)
        L.cyl(0.09, 0.6, at(p, z=0.3), red, fitted=True, tint=(1.3, 0.5, 0.4))
        L.cyl(0.03, 0.12, at(p, z=0.66), L.tex("black", tex_plain, (30, 30, 30)), 0.2)
    p = L.against_wall(0.4, 0.4)
    if p is not None:  # floor lamp
        L.cyl(0.15, 0.03, at(p, z=0.015), L.tex("metal", tex_metal), 0.3)
        L.cyl(0.015, 1.4, at(p, z=0.7), L.tex("metal", tex_metal), 0.3)
        L.cyl(
            0.2,
            0.3,
            at(p, z=1.5),
            L.tex("shade", tex_stripes, [(240, 220, 170), (220, 190, 140)]),
            0.3,
        )
        L.fill((p @ np.array([0, 0, 1.3, 1]))[:3], np.array([0.5, 0.35, 0.2]))
    spines = L.tex("spines", tex_spines, BOOKS)
    p = L.against_wall(1.4, 0.35, wall=2)
    if p is not None:
        shelf(L, p, 1.4, 0.35, 1.2, L.tex("shelfwood", tex_wood, WOODS[3], 4), spines, shelves=3)
        small_objects(L, p, 1.2, 0.25, 1.225, 4, ("can", "ball", "box"))
    window(
        L, 1.2, 1.2, 0.9, L.tex("wframe", tex_plain, (245, 245, 240)), wall=int(r.choice([1, 3]))
    )
    decorate_walls(L, 3, L.tex("gold", tex_metal, 200))
    return dict(
        ambient=(0.22, 0.18, 0.14),
        camera=CameraPath(height=(1.1, 1.7), look_dist=(1.0, 3.0)),
        white_balance=(1.05, 0.98, 0.9),
    )


def furnish_heads(L: Layout):
    r = L.rng
    L.room(
        L.tex(
            "floor",
            tex_tiles,
            4,
            [(110, 115, 125), (95, 100, 110), (125, 125, 130)],
            (80, 80, 85),
            3,
            0.1,
        ),
        L.tex("wall", tex_plaster, (205, 215, 225)),
        L.tex("ceil", tex_ceiling),
        floor_scale=2.0,
        skirting=L.tex("skirt", tex_plain, (90, 90, 95)),
    )
    W, D, H = L.size
    L.light(W / 2, D / 2, 1.0, (0.9, 0.95, 1.05))
    L.fill(np.array([W - 0.5, 0.5, 2.0]), np.array([0.3, 0.32, 0.35]))
    desk = L.against_wall(1.8, 0.75, wall=0)
    top = L.tex("desk", tex_plain, (235, 235, 230), 0.08)
    table(L, desk, 1.8, 0.75, 0.74, top, L.tex("metal", tex_metal), poi=0)
    skins = [(225, 225, 220), (200, 170, 140), (160, 160, 165), (235, 205, 180)]
    for k in range(int(r.integers(3, 5))):
        x = -0.65 + k * 0.42 + r.normal(0, 0.04)
        base = at(desk, x, r.uniform(-0.1, 0.15), 0.74, r.uniform(-0.6, 0.6))
        skin = L.tex(f"skin{k}", tex_skin, skins[k % len(skins)])
        L.box((0.16, 0.16, 0.05), at(base, z=0.025), L.tex("black", tex_plain, (35, 35, 38)), 0.3)
        L.cyl(0.045, 0.12, at(base, z=0.11), skin, 0.3)
        L.sphere((0.18, 0.21, 0.25), at(base, 0, 0.0, 0.29), skin, 0.35)
        L.sphere((0.04, 0.05, 0.06), at(base, 0, 0.1, 0.28), skin, 0.2)  # nose
        for sx in (-1, 1):
            L.sphere(
                (0.03, 0.02, 0.02),
                at(base, sx * 0.04, 0.095, 0.32),
                L.tex("eye", tex_plain, (40, 40, 50)),
                0.1,
            )
        L.poi((base @ np.array([0, 0, 0.3, 1]))[:3], 3.0)
    monitor(
        L,
        at(desk, 0.6, -0.2, 0.74, 0.3),
        L.unique(tex_screen),
        L.tex("black", tex_plain, (35, 35, 38)),
    )
    wp = L.on_wall(1.6, 1.0, 1.0, wall=2)
    if wp is not None:
        L.box(
            (1.6, 0.02, 1.0),
            at(wp, 0, 0.012, 1.5),
            L.unique(tex_whiteboard),
            (1.6, 1.0),
            fitted=True,
            obstacle=False,
        )
        L.poi((wp @ np.array([0, 0, 1.5, 1]))[:3], 1.0)
    spines = L.tex("spines", tex_spines, BOOKS)
    p = L.against_wall(0.8, 0.4)
    if p is not None:
        shelf(L, p, 0.8, 0.4, 1.8, L.tex("shelf", tex_plain, (200, 200, 205)), spines, shelves=5)
    p = L.against_wall(0.5, 0.6)
    if p is not None:
        cabinet(L, p, 0.5, 0.6, 1.1, L.tex("filing", tex_door, (120, 125, 135)), doors=1)
    for _ in range(3):
        p = L.in_room(0.4, 0.3, clearance=0.2)
        if p is not None:
            bh = r.uniform(0.25, 0.45)
            L.box((0.4, 0.3, bh), at(p, z=bh / 2), L.tex("cardboard", tex_cardboard), 0.5)
    p = L.in_room(0.45, 0.45, clearance=0.2)
    if p is not None:
        chair(
            L,
            p,
            L.tex("chairseat", tex_carpet, (40, 45, 70)),
            L.tex("black", tex_plain, (35, 35, 38)),
        )
    decorate_walls(L, 3, None)
    return dict(
        ambient=(0.3, 0.31, 0.33), camera=CameraPath(height=(1.2, 1.6), look_dist=(0.8, 2.4))
    )


def furnish_office(L: Layout):
    r = L.rng
    L.room(
        L.tex(
            "floor",
            tex_tiles,
            4,
            [(80, 90, 110), (70, 80, 95), (95, 100, 115)],
            (60, 60, 70),
            2,
            0.12,
        ),
        L.tex("wall", tex_plaster, (230, 228, 220)),
        L.tex("ceil", tex_ceiling),
        floor_scale=2.0,
        skirting=L.tex("skirt", tex_plain, (60, 60, 65)),
    )
    W, D, H = L.size
    for x in (W / 3, 2 * W / 3):
        for y in (D / 3, 2 * D / 3):
            L.light(x, y, 0.45, (1.0, 1.0, 1.0), shadows=x < W / 2)
    top = L.tex("desk", tex_wood, WOODS[4], 2)
    black = L.tex("black", tex_plain, (35, 35, 38))
    seat = L.tex("chairseat", tex_carpet, (50, 60, 90))
    kb = L.tex("keyboard", tex_keyboard)
    for i in range(2):
        for j in range(int(r.integers(2, 4))):
            x = W * (0.3 + 0.4 * i) + r.normal(0, 0.1)
            y = D * (0.25 + 0.25 * j) + r.normal(0, 0.05)
            yaw = r.choice([0, math.pi]) + r.normal(0, 0.05)
            p = L.in_room(
                1.4, 0.7, (x - 0.05, y - 0.05, x + 0.05, y + 0.05), yaw=yaw, clearance=0.25
            )
            if p is None:
                continue
            table(L, p, 1.4, 0.7, 0.73, top, L.tex("metal", tex_metal), poi=0)
            monitor(
                L,
                at(p, r.uniform(-0.3, 0.3), -0.15, 0.73, r.normal(0, 0.15)),
                L.unique(tex_screen),
                black,
            )
            L.box((0.44, 0.14, 0.02), at(p, 0, 0.12, 0.74), kb, (0.44, 0.14), fitted=True)
            small_objects(L, at(p, 0.45, 0.05, 0), 0.4, 0.4, 0.73, 2, ("mug", "can", "box"))
            chair(L, at(p, r.normal(0, 0.1), 0.6, 0, math.pi + r.normal(0, 0.3)), seat, black)
            L.poi((p @ np.array([0, 0, 0.9, 1]))[:3], 2.0)
    for _ in range(3):
        p = L.against_wall(0.8, 0.5)
        if p is not None:
            cabinet(
                L,
                p,
                0.8,
                0.5,
                1.2,
                L.tex("filing", tex_door, (150, 150, 155)),
                L.tex("metal", tex_metal),
            )
            small_objects(L, p, 0.7, 0.4, 1.235, 2, ("box", "can"))
    wp = L.on_wall(2.0, 1.1, 0.95)
    if wp is not None:
        L.box(
            (2.0, 0.02, 1.1),
            at(wp, 0, 0.012, 1.5),
            L.unique(tex_whiteboard),
            (2.0, 1.1),
            fitted=True,
            obstacle=False,
        )
        L.poi((wp @ np.array([0, 0, 1.5, 1]))[:3], 1.5)
    for _ in range(2):
        window(L, 1.4, 1.3, 0.9, L.tex("wframe", tex_metal, 150))
    decorate_walls(L, 4, L.tex("frame", tex_metal, 120))
    for _ in range(2):
        p = L.against_wall(0.5, 0.5)
        if p is not None:
            plant(L, p, L.tex("pot", tex_plain, (230, 230, 230)), L.tex("leaves", tex_foliage), 1.4)
    door(L, L.tex("roomdoor", tex_door, (140, 100, 70)), L.tex("doorframe", tex_metal, 150))
    return dict(
        ambient=(0.32, 0.32, 0.33),
        camera=CameraPath(height=(1.3, 1.8), look_dist=(1.0, 3.5), speed=0.014),
    )


def furnish_pumpkin(L: Layout):
    r = L.rng
    walls = [
        L.tex("wallgreen", tex_plaster, (190, 205, 150)),
        L.tex("wallyellow", tex_plaster, (235, 215, 150)),
    ]
    L.room(
        L.tex("floor", tex_wood, WOODS[3], 6),
        [walls[0], walls[1], walls[0], walls[1]],
        L.tex("ceil", tex_plaster, (240, 238, 230), 0.03),
        skirting=L.tex("skirt", tex_wood, WOODS[1], 2),
    )
    W, D, H = L.size
    L.light(W * 0.4, D * 0.5, 0.9, (1.0, 0.92, 0.8))
    L.fill(np.array([W - 0.4, D - 0.4, 2.2]), np.array([0.3, 0.3, 0.25]))
    p = L.in_room(1.2, 0.8, (W * 0.4, D * 0.4, W * 0.6, D * 0.6), clearance=0.6)
    table(
        L,
        p,
        1.2,
        0.8,
        0.72,
        L.tex("tabletop", tex_marble, (225, 220, 210), (120, 100, 90)),
        L.tex("black", tex_plain, (35, 35, 38)),
    )
    pk = L.tex("pumpkin", tex_pumpkin)
    for _ in range(int(r.integers(1, 3))):
        s = r.uniform(0.25, 0.4)
        q = at(p, r.uniform(-0.3, 0.3), r.uniform(-0.15, 0.15), 0.72)
        L.sphere((s, s, s * 0.75), at(q, z=s * 0.375), pk, (math.pi * s / 1.0, 0.3))
        L.cyl(0.015, 0.06, at(q, z=s * 0.75 + 0.02), L.tex("stem", tex_plain, (80, 90, 40)), 0.1)
        L.poi((q @ np.array([0, 0, 0.15, 1]))[:3], 4.0)
    small_objects(L, at(p, 0, 0, 0), 1.1, 0.7, 0.72, 3, ("bowl", "can", "mug"))
    cb = L.tex("cardboard", tex_cardboard)
    for _ in range(int(r.integers(2, 4))):
        q = L.against_wall(0.6, 0.45)
        if q is None:
            continue
        z = 0.0
        for _k in range(int(r.integers(1, 4))):
            bw, bd, bh = r.uniform(0.4, 0.6), r.uniform(0.3, 0.45), r.uniform(0.25, 0.45)
            L.box((bw, bd, bh), at(q, r.normal(0, 0.03), 0, z + bh / 2, r.normal(0, 0.08)), cb, 0.6)
            z += bh
        L.poi((q @ np.array([0, 0, z / 2, 1]))[:3], 1.0)
    spines = L.tex("spines", tex_spines, BOOKS)
    q = L.against_wall(1.2, 0.4)
    if q is not None:
        shelf(
            L,
            q,
            1.2,
            0.4,
            1.6,
            L.tex("shelfwood", tex_wood, WOODS[4], 4),
            spines,
            shelves=4,
            fill=0.6,
        )
    q = L.against_wall(1.4, 0.7)
    if q is not None:
        table(L, q, 1.4, 0.7, 0.74, L.tex("desk", tex_wood, WOODS[2], 3), poi=0)
        monitor(
            L, at(q, 0, -0.1, 0.74), L.unique(tex_screen), L.tex("black", tex_plain, (35, 35, 38))
        )
        L.poi((q @ np.array([0, 0, 1.0, 1]))[:3], 1.5)
    for _ in range(2):
        q = L.against_wall(0.5, 0.5)
        if q is not None:
            plant(L, q, L.tex("pot", tex_concrete, 140), L.tex("leaves", tex_foliage), 1.3)
    window(L, 1.0, 1.2, 0.9, L.tex("wframe", tex_plain, (245, 245, 240)))
    decorate_walls(L, 4, L.tex("frame", tex_wood, WOODS[3]))
    return dict(
        ambient=(0.27, 0.27, 0.22),
        camera=CameraPath(height=(1.2, 1.7), look_dist=(0.9, 2.8)),
        white_balance=(1.0, 1.0, 0.92),
    )


def furnish_kitchen(L: Layout):
    r = L.rng
    L.room(
        L.tex("floor", tex_checker, 6, (225, 220, 210), (70, 70, 80)),
        L.tex("wall", tex_plaster, (240, 238, 232), 0.04),
        L.tex("ceil", tex_plaster, (245, 245, 245), 0.03),
        floor_scale=1.8,
    )
    W, D, H = L.size
    L.light(W * 0.3, D / 2, 0.6)
    L.light(W * 0.7, D / 2, 0.6)
    door_tex = L.tex(
        "cabinet", tex_door, r.choice(np.array([(235, 235, 230), (150, 110, 70), (120, 150, 170)]))
    )
    counter_top = L.tex("counter", tex_marble)
    splash = L.tex(
        "splash",
        tex_tiles,
        8,
        [(250, 250, 250), (180, 210, 220), (230, 240, 245)],
        (150, 150, 150),
        3,
        0.04,
    )
    for wall in (0, 1):
        length = W if wall == 0 else D
        run = length - 1.0
        p = L.against_wall(run, 0.6, wall=wall, clearance=0.0, gap=0.01)
        if p is None:
            continue
        cabinet(L, p, run, 0.6, 0.88, door_tex, counter_top, poi=1.5)
        L.box((run, 0.02, 0.6), at(p, 0, -0.29, 1.2), splash, 1.2, obstacle=False)
        doors_box(L, (run, 0.35, 0.7), at(p, 0, -0.125, 1.85), door_tex)
        small_objects(L, at(p, 0, 0.05, 0), run - 0.2, 0.4, 0.915, 6, ("mug", "can", "bowl", "box"))
        L.poi((p @ np.array([0, 0, 1.2, 1]))[:3], 2.0)
        L.wall_items.append((wall, 0.3, length - 0.3, 0.0, 2.3))
    p = L.against_wall(0.8, 0.7, wall=2)
    if p is not None:  # fridge
        L.box((0.8, 0.7, 1.85), at(p, z=0.925), L.tex("fridge", tex_metal, 210), (0.8, 1.85))
        L.box(
            (0.03, 0.04, 0.6), at(p, 0.32, 0.37, 1.2), L.tex("black", tex_plain, (35, 35, 38)), 0.2
        )
        L.box(
            (0.3, 0.01, 0.4), at(p, -0.1, 0.355, 1.3), L.unique(tex_poster), (0.3, 0.4), fitted=True
        )
        L.poi((p @ np.array([0, 0.35, 1.2, 1]))[:3], 1.0)
    q = L.in_room(1.2, 0.8, (W * 0.45, D * 0.55, W * 0.6, D * 0.7), clearance=0.5)
    if q is not None:
        table(L, q, 1.2, 0.8, 0.75, L.tex("tabletop", tex_wood, WOODS[0], 3), poi=1.5)
        small_objects(L, q, 1.0, 0.6, 0.75, 4, ("bowl", "mug", "can", "ball"))
        for sx in (-1, 1):
            L.cyl(
                0.17,
                0.62,
                at(q, sx * 0.85, 0, 0.31),
                L.tex("stool", tex_tartan, [(170, 40, 40), (230, 230, 230)]),
                0.3,
            )
    window(L, 1.2, 1.0, 1.1, L.tex("wframe", tex_plain, (245, 245, 240)), wall=3)
    decorate_walls(L, 2, L.tex("frame", tex_plain, (40, 40, 40)))
    return dict(
        ambient=(0.33, 0.33, 0.33), camera=CameraPath(height=(1.3, 1.75), look_dist=(0.9, 3.0))
    )


def furnish_stairs(L: Layout):
    r = L.rng
    L.room(
        L.tex("floor", tex_tiles, 4, [(170, 160, 145), (150, 140, 130)], (110, 105, 100), 3, 0.1),
        L.tex("wall", tex_concrete, 185),
        L.tex("ceil", tex_plaster, (235, 235, 235), 0.03),
        floor_scale=2.4,
        wall_scale=2.4,
    )
    W, D, H = L.size
    L.light(W * 0.5, D * 0.35, 0.7)
    L.light(W * 0.5, D * 0.8, 0.6)
    steps, rise, run, width = 12, 0.18, 0.28, 1.3
    x0 = 0.9
    step_tex, nose = (
        L.tex("step", tex_wood, WOODS[1], 4),
        L.tex("nose", tex_stripes, [(230, 190, 40), (40, 40, 40)]),
    )
    riser = L.tex("riser", tex_plaster, (120, 135, 160), 0.12)
    for k in range(steps):
        top = (k + 1) * rise
        L.box(
            (run, width, top),
            yaw_pose(0, (x0 + (k + 0.5) * run, D - width / 2, top / 2)),
            riser,
            0.6,
            walkable=True,
        )
        L.box(
            (run + 0.02, width, 0.03),
            yaw_pose(0, (x0 + (k + 0.5) * run, D - width / 2, top + 0.015)),
            step_tex,
            1.0,
            walkable=True,
        )
        L.box(
            (0.05, width, 0.031),
            yaw_pose(0, (x0 + k * run + 0.025, D - width / 2, top + 0.016)),
            nose,
            0.5,
            walkable=True,
        )
    land = W - (x0 + steps * run)
    top = steps * rise
    L.box(
        (land, width + 0.8, top),
        yaw_pose(0, (W - land / 2, D - (width + 0.8) / 2, top / 2)),
        riser,
        0.8,
        walkable=True,
    )
    L.box(
        (land, width + 0.8, 0.03),
        yaw_pose(0, (W - land / 2, D - (width + 0.8) / 2, top + 0.015)),
        step_tex,
        1.0,
        walkable=True,
    )
    metal = L.tex("metal", tex_metal)
    y_rail = D - width
    for k in range(0, steps, 2):
        z = (k + 1) * rise
        L.cyl(0.02, 0.9, yaw_pose(0, (x0 + (k + 0.5) * run, y_rail + 0.05, z + 0.45)), metal, 0.3)
    ang = math.atan2(rise, run)
    length = steps * math.hypot(rise, run)
    rail = np.eye(4)
    rail[:3, :3] = np.array(
        [[math.cos(ang), 0, -math.sin(ang)], [0, 1, 0], [math.sin(ang), 0, math.cos(ang)]]
    )
    rail[:3, 3] = (x0 + steps * run / 2, y_rail + 0.05, steps * rise / 2 + 0.95)
    L.box((length, 0.06, 0.05), rail, L.tex("handrail", tex_wood, WOODS[3], 4), 1.0)
    for k in range(steps):
        L.poi(np.array([x0 + (k + 0.5) * run, D - width / 2, (k + 1) * rise]), 1.0)
    L.poi(np.array([W - land / 2, D - 0.5, top + 0.8]), 2.0)
    L.footprints.append((0, D - width - 0.2, W, D))
    door(L, L.tex("roomdoor", tex_door, (90, 110, 140)), L.tex("doorframe", tex_metal, 150), wall=0)
    p = L.against_wall(1.2, 0.4, wall=0)
    if p is not None:  # bench
        L.box((1.2, 0.4, 0.06), at(p, z=0.45), L.tex("bench", tex_wood, WOODS[0], 3), 1.0)
        for sx in (-1, 1):
            L.box((0.06, 0.4, 0.45), at(p, sx * 0.55, 0, 0.225), metal, 0.4)
        L.poi((p @ np.array([0, 0, 0.5, 1]))[:3], 1.0)
    p = L.against_wall(1.0, 0.12, wall=3)
    if p is not None:  # radiator
        L.box(
            (1.0, 0.1, 0.6),
            at(p, z=0.45),
            L.tex("radiator", tex_stripes, [(235, 235, 235), (190, 190, 190)]),
            0.3,
        )
    decorate_walls(L, 5, L.tex("frame", tex_plain, (30, 30, 30)), z=(1.2, 1.8))
    for _ in range(3):  # posters along the stairwell wall, higher up
        w, h = r.uniform(0.4, 0.7), r.uniform(0.5, 0.8)
        wp = L.on_wall(w, h, r.uniform(2.0, 2.8), wall=2)
        if wp is not None:
            poster(L, wp, w, h, L.wall_items[-1][3], L.unique(tex_poster), None)
    p = L.against_wall(0.4, 0.4, wall=1)
    if p is not None:
        L.cyl(
            0.2, 0.7, at(p, z=0.35), L.tex("bin", tex_stripes, [(40, 110, 60), (30, 90, 50)]), 0.3
        )
    return dict(ambient=(0.3, 0.3, 0.3), camera=CameraPath(height=(1.3, 1.7), look_dist=(0.9, 3.5)))
