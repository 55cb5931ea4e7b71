"""The table of scene styles and :func:`build_scene`, which turns (style, seed, scene) into a
:class:`~mincd_bench.data.synthetic.scene.SceneSpec`.

A style furnishes a closed room (floor, walls, ceiling) of a random size in its range with box /
cylinder / ellipsoid parts (:mod:`~mincd_bench.data.synthetic.seven_scenes`,
:mod:`~mincd_bench.data.synthetic.stand_ins`), each textured from its *local* surface coordinates
(so a surface point has the same colour in every view), with point lights, points of interest for
the camera to look at, and the style's sensor model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mincd_bench.data.synthetic.layout import Layout
from mincd_bench.data.synthetic.scene import SceneSpec, Sensor
from mincd_bench.data.synthetic.seeds import crc
from mincd_bench.data.synthetic.seven_scenes import (
    furnish_chess,
    furnish_fire,
    furnish_heads,
    furnish_kitchen,
    furnish_office,
    furnish_pumpkin,
    furnish_stairs,
)
from mincd_bench.data.synthetic.stand_ins import furnish_realsense, furnish_rgbdv2, furnish_scannet


@dataclass(frozen=True)
class Style:
    """One scene style: how to furnish it, the room size range (m) and the sensor."""

    build: Callable[[Layout], dict]
    room: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    sensor: Sensor = field(default_factory=Sensor)


SEVEN_SCENES = ("chess", "fire", "heads", "office", "pumpkin", "kitchen", "stairs")
STAND_INS = ("rgbdv2-like", "scannet-like", "realsense-like")

STYLES: dict[str, Style] = {
    "chess": Style(furnish_chess, ((4.0, 4.4), (3.4, 3.8), (2.5, 2.7))),
    "fire": Style(furnish_fire, ((4.5, 5.0), (3.9, 4.3), (2.7, 2.9))),
    "heads": Style(furnish_heads, ((3.2, 3.6), (3.0, 3.3), (2.4, 2.6))),
    "office": Style(furnish_office, ((6.0, 7.0), (4.8, 5.4), (2.7, 2.9))),
    "pumpkin": Style(furnish_pumpkin, ((4.4, 4.8), (3.8, 4.2), (2.6, 2.8))),
    "kitchen": Style(furnish_kitchen, ((5.0, 5.4), (3.5, 3.8), (2.5, 2.7))),
    "stairs": Style(furnish_stairs, ((4.6, 4.8), (5.2, 5.6), (4.6, 5.0))),
    "rgbdv2-like": Style(
        furnish_rgbdv2,
        ((4.5, 6.0), (4.0, 5.5), (2.6, 2.9)),
        Sensor(fx=570.3, fy=570.3, cx=320.0, cy=240.0, invalid=0),
    ),
    "scannet-like": Style(
        furnish_scannet,
        ((4.0, 7.0), (3.5, 6.0), (2.5, 3.0)),
        Sensor(
            fx=577.9,
            fy=577.9,
            cx=319.5,
            cy=239.5,
            invalid=0,
            noise_mult=2.5,
            blob_frac=0.03,
            speckle=0.004,
            edge_rel=0.03,
            baseline=0.06,
            color_noise=2.5,
            blur_sigma=0.9,
        ),
    ),
    "realsense-like": Style(
        furnish_realsense,
        ((4.5, 7.0), (4.0, 6.0), (2.5, 2.9)),
        Sensor(
            fx=615.0,
            fy=615.0,
            cx=320.0,
            cy=240.0,
            invalid=0,
            noise_mult=2.0,
            min_depth=0.2,
            max_depth=4.0,
            grazing_deg=75.0,
            baseline=0.05,
            blob_frac=0.06,
            speckle=0.02,
            dark_drop=0.8,
            edge_rel=0.025,
            color_noise=2.0,
        ),
    ),
}


def build_scene(
    style: str, seed: int, scene_name: str | None = None, scene_index: int = 0
) -> SceneSpec:
    """The scene of ``style`` for ``seed`` (and, for stand-ins, ``scene_index`` 0..6 = S1..S7).

    Deterministic: the same arguments give the same scene.
    """
    spec = STYLES[style]
    name = scene_name or style
    rng = np.random.default_rng([seed, crc(style), scene_index])
    size = [rng.uniform(*rg) for rg in spec.room]
    L = Layout(rng, size)
    L.scene_index = scene_index
    extra = spec.build(L)
    return L.finish(name, style, extra.pop("camera"), spec.sensor, extra.pop("ambient"), **extra)
