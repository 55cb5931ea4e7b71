"""What a synthetic scene is: parts, sensor, camera path and the :class:`SceneSpec` that holds them.

World frame: metres, z up, the room spans ``[0, W] x [0, D] x [0, H]``. A part's local frame is
centred on its primitive. Textures are ``(TEX, TEX, 3)`` uint8 RGB tiles; ``Part.scale`` is how
many metres one tile covers along the two surface axes. A style builds a spec
(:mod:`~mincd_bench.data.synthetic.styles`); the renderer reads it
(:mod:`~mincd_bench.data.synthetic.runtime`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TEX = 512  # texels per texture tile side
BOX, CYL, SPHERE = 0, 1, 2  # Part.shape


@dataclass
class Part:
    """One primitive of a scene.

    Attributes:
        shape: ``BOX`` (size = full extents), ``CYL`` (size = (2r, 2r, h), axis local z) or
            ``SPHERE`` (size = full extents of the ellipsoid).
        size: ``(3,)`` metres.
        pose: ``(4, 4)`` local-to-world.
        material: texture name (key of ``SceneSpec.textures``).
        scale: metres covered by one texture tile along the surface axes (a, b).
        offset: texture offset in tiles (a, b); random for tiling textures, 0.5 for fitted ones.
        tint: RGB multiplier of the texture.
        emissive: lamps and windows: drawn unshaded.
        obstacle: the camera keeps clear of it (False for wall decorations).
        walkable: its top is floor the camera may walk on (stairs, landings).
    """

    shape: int
    size: np.ndarray
    pose: np.ndarray
    material: str
    scale: tuple[float, float] = (1.0, 1.0)
    offset: tuple[float, float] = (0.0, 0.0)
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    emissive: bool = False
    obstacle: bool = True
    walkable: bool = False


@dataclass(frozen=True)
class Sensor:
    """Camera and depth-sensor model of a style.

    Depth noise is Gaussian with ``sigma(z) = noise_mult * (0.0012 + 0.0019 (z - 0.4)^2)`` metres
    (the Kinect axial model of Nguyen et al. 2012), then quantised to millimetres. Holes: outside
    ``[min_depth, max_depth]``, grazing angles over ``grazing_deg``, depth edges (relative jump
    over ``edge_rel`` to a 4-neighbour), projector shadows of a structured-light / stereo
    baseline ``baseline`` (m), random blobs covering ``blob_frac`` of the image, per-pixel
    speckle ``speckle``, and ``dark_drop`` of the pixels on very dark surfaces (albedo < 0.06).
    """

    fx: float = 585.0
    fy: float = 585.0
    cx: float = 320.0
    cy: float = 240.0
    invalid: int = 65535
    noise_mult: float = 1.0
    min_depth: float = 0.45
    max_depth: float = 6.0
    grazing_deg: float = 80.0
    edge_rel: float = 0.04
    baseline: float = 0.075
    blob_frac: float = 0.01
    speckle: float = 0.002
    dark_drop: float = 0.3
    color_noise: float = 1.5  # grey levels (0-255), Gaussian
    blur_sigma: float = 0.6  # optics blur of the colour image, pixels
    vignette: float = 0.25  # brightness loss at the image corners


@dataclass
class CameraPath:
    """How the camera moves. ``walk``: a smooth closed loop through the free space of the room,
    looking at points of interest; ``orbit``: a loop around ``centre`` at ``radius`` (m).
    Heights are above the floor the camera stands on; ``speed`` is metres per frame."""

    mode: str = "walk"
    height: tuple[float, float] = (1.2, 1.8)
    speed: float = 0.012
    look_dist: tuple[float, float] = (1.0, 3.2)
    margin: float = 0.45
    centre: tuple[float, float, float] | None = None
    radius: tuple[float, float] = (1.0, 1.6)


@dataclass
class SceneSpec:
    """A complete scene: what the renderer needs, nothing more."""

    name: str
    style: str
    room: np.ndarray
    parts: list[Part]
    textures: dict[str, np.ndarray]
    lights: list[tuple[np.ndarray, np.ndarray, bool]]  # position, RGB intensity, casts shadows
    ambient: np.ndarray
    pois: list[tuple[np.ndarray, float]]
    camera: CameraPath
    sensor: Sensor
    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
