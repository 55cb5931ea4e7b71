"""Rendering one frame of a :class:`~mincd_bench.data.synthetic.runtime.SceneRuntime`.

One ray per pixel (:func:`cast` -> :class:`Hits`); colour (:func:`colour_image`): trilinear
mip-mapped texture lookup, Lambertian shading from the scene's point lights with ray-traced
shadows, gamma, exposure and white balance, vignetting, optics blur and sensor noise; depth
(:func:`depth_image`): the ray's z with Kinect-like noise and holes (see
:class:`~mincd_bench.data.synthetic.scene.Sensor`). Per-pixel arrays are channel-first ``(C, N)``
(N = H * W) so that every operation runs on contiguous rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mincd_bench.data.synthetic.runtime import MIP_LEVELS, SceneRuntime, Triangles


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@dataclass
class Hits:
    """What the ray of each pixel hit, over the N = H * W pixels of a frame.

    Attributes:
        good: ``(N,)`` bool, the ray hit a surface.
        z: ``(N,)`` float32 depth of the hit (the ray parameter, rays have z = 1), 0 where none.
        dirs: ``(3, N)`` world ray directions; ``points``: ``(3, N)`` world hit points.
        surface: the hit triangle's :class:`~mincd_bench.data.synthetic.runtime.Triangles`
            values, ``(C, N)`` (triangle 0 where nothing was hit).
        tex: ``(2, N)`` texture coordinates of the hit within its tile, in [0, 1).
        normal: ``(3, N)`` world surface normal at the hit, turned towards the camera.
        cos: ``(N,)`` cosine of the angle between the ray and the surface normal.
    """

    good: np.ndarray
    z: np.ndarray
    dirs: np.ndarray
    points: np.ndarray
    surface: Triangles
    tex: np.ndarray
    normal: np.ndarray
    cos: np.ndarray


def cast(rt: SceneRuntime, camera_to_world: np.ndarray) -> Hits:
    """Casts the rays of every pixel from ``camera_to_world (4, 4)`` and interpolates what they
    hit."""
    rot = camera_to_world[:3, :3].astype(np.float32)
    origin = camera_to_world[:3, 3].astype(np.float32)
    dirs = rot[:, :1] * rt.dirs[0] + rot[:, 1:2] * rt.dirs[1] + rot[:, 2:3]  # (3, N) = R d, d_z = 1
    rays = np.empty((rt.h * rt.w, 6), np.float32)
    rays[:, :3] = origin
    rays[:, 3:] = dirs.T
    hit = rt.cast(rays)
    z = hit["t_hit"]
    good = np.isfinite(z)
    z = np.where(good, z, 0).astype(np.float32)
    tri = np.where(good, hit["primitive_ids"], 0).astype(np.int64)
    surface = rt.triangles.take(tri)
    uvs = hit["primitive_uvs"].T
    bu, bv = uvs[0], uvs[1]
    tex = surface.tex.at(bu, bv)
    np.mod(tex, 1.0, out=tex)
    normal = surface.normal.at(bu, bv)
    facing = _dot(normal, dirs)
    normal *= np.where(facing > 0, np.float32(-1), np.float32(1))
    return Hits(
        good,
        z,
        dirs,
        origin[:, None] + dirs * z,
        surface,
        tex,
        normal,
        np.abs(facing) / rt.dir_norm,
    )


def albedo(rt: SceneRuntime, hits: Hits) -> np.ndarray:
    """``(N, 3)`` float32 surface colour in [0, 1] (tinted): trilinear mip-mapping, the level from
    the pixel's footprint on the surface in texels."""
    surface = hits.surface
    footprint = hits.z / (rt.k[0, 0] * np.maximum(hits.cos, 0.3)) * surface.texels_per_metre
    level = np.clip(np.log2(np.maximum(footprint, 1e-6)), 0, MIP_LEVELS - 1 - 1e-3).astype(
        np.float32
    )
    lo = level.astype(np.int32)
    frac = (level - lo)[:, None]
    atlas, tex = rt.atlas, hits.tex
    out = None
    for lvl in (lo, lo + 1):  # the two nearest levels, one remap each (all levels share one image)
        size = atlas.size[lvl]
        mx = atlas.x[lvl] + surface.cell[0] * (size + 2) + tex[0] * size
        my = atlas.y[lvl] + surface.cell[1] * (size + 2) + tex[1] * size
        sample = cv2.remap(
            atlas.image,
            mx.reshape(rt.h, rt.w),
            my.reshape(rt.h, rt.w),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).reshape(-1, 3)
        out = sample * (1 - frac) if out is None else out + sample * frac
    out *= surface.tint.T * np.float32(1 / 255.0)
    return out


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


def colour_image(
    rt: SceneRuntime, hits: Hits, surface_colour: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB: ``surface_colour (N, 3)`` (:func:`albedo`) shaded, then the camera's
    exposure, white balance, vignetting, blur and noise."""
    spec, sensor = rt.spec, rt.spec.sensor
    emissive = hits.surface.emissive
    shade = _shading(rt, hits.points, hits.normal, hits.surface.part, hits.z, hits.good & ~emissive)
    np.power(shade, np.float32(1 / 2.2), out=shade)
    shade[:, emissive] = 1.0
    color = surface_colour * shade.T
    color *= (spec.exposure * 255.0) * np.asarray(spec.white_balance, np.float32)
    color = color.reshape(rt.h, rt.w, 3) * rt.vignette
    if sensor.blur_sigma > 0:
        color = cv2.GaussianBlur(color, (0, 0), sensor.blur_sigma)
    color += rt.noise(rng, "rgb") * sensor.color_noise
    color += 0.5
    return np.clip(color, 0, 255, out=color).astype(np.uint8)


def depth_image(
    rt: SceneRuntime, hits: Hits, surface_colour: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """``(H, W)`` uint16 millimetres, ``sensor.invalid`` where the sensor sees nothing: out of
    range, grazing, at depth edges, in the projector's shadow, in random blobs and speckle, on
    very dark surfaces (``surface_colour``); then axial noise."""
    sensor, h, w = rt.spec.sensor, rt.h, rt.w
    zi = hits.z.reshape(h, w)
    valid = hits.good.reshape(h, w) & (zi >= sensor.min_depth) & (zi <= sensor.max_depth)
    valid &= hits.cos.reshape(h, w) > math.cos(math.radians(sensor.grazing_deg))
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
        field = cv2.resize(
            rng.standard_normal((h // 40 + 2, w // 40 + 2)).astype(np.float32),
            (w, h),
            interpolation=cv2.INTER_CUBIC,
        )
        field += 0.5 * cv2.resize(
            rng.standard_normal((h // 10 + 2, w // 10 + 2)).astype(np.float32),
            (w, h),
            interpolation=cv2.INTER_CUBIC,
        )
        thr = np.quantile(field[::4, ::4], 1 - sensor.blob_frac)
        valid &= field <= thr
    valid &= rt.noise(rng, "uniform") >= sensor.speckle
    dark = (surface_colour.mean(1) < 0.06).reshape(h, w)  # IR-absorbing (very dark) surfaces
    valid &= ~(dark & (rt.noise(rng, "uniform") < sensor.dark_drop))
    sigma = sensor.noise_mult * (0.0012 + 0.0019 * (zi - 0.4) ** 2)
    noisy = zi + sigma * rt.noise(rng, "normal")
    valid &= (noisy >= sensor.min_depth) & (noisy <= sensor.max_depth)
    mm = np.clip(np.rint(noisy * 1000.0), 1, 65534).astype(np.uint16)
    return np.where(valid, mm, np.uint16(sensor.invalid)).astype(np.uint16)


def camera_normals(rt: SceneRuntime, hits: Hits, camera_to_world: np.ndarray) -> np.ndarray:
    """The exact surface normal of each pixel's hit in the camera frame (x right, y down, z
    forward), ``(H, W, 3)`` float32 unit vectors facing the camera; 0 where the ray hit nothing.
    Geometry only: the sensor's depth noise and dropouts do not touch it
    (``data.image_normals=rendered``)."""
    rot = camera_to_world[:3, :3].astype(np.float64)
    n = rot.T @ hits.normal.astype(np.float64)  # (3, N) world -> camera
    norm = np.linalg.norm(n, axis=0)
    n = np.where(hits.good & (norm > 0), n / np.where(norm > 0, norm, 1.0), 0.0)
    return n.T.reshape(rt.h, rt.w, 3).astype(np.float32)


def render(
    rt: SceneRuntime, camera_to_world: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Renders one frame ->
    ``(rgb (H, W, 3) uint8, depth (H, W) uint16 mm, invalid = sensor.invalid)``; ``rng`` draws the
    frame's sensor noise (colour first, then depth)."""
    hits = cast(rt, camera_to_world)
    surface_colour = albedo(rt, hits)
    return colour_image(rt, hits, surface_colour, rng), depth_image(rt, hits, surface_colour, rng)


def render_normals(rt: SceneRuntime, camera_to_world: np.ndarray) -> np.ndarray:
    """One frame's exact camera-frame normal map (:func:`camera_normals`), from the rays alone."""
    return camera_normals(rt, cast(rt, camera_to_world), camera_to_world)
