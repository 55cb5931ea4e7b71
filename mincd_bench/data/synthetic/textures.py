"""Tileable procedural materials, ``(TEX, TEX, 3)`` uint8 RGB, and the palettes the styles draw
from.

Each ``tex_*(rng, ...)`` makes one tile from its own seeded generator (see
:meth:`~mincd_bench.data.synthetic.layout.Layout.tex`); the noise helpers here also serve
:mod:`~mincd_bench.data.synthetic.pictures`.
"""

from __future__ import annotations

import cv2
import numpy as np

from mincd_bench.data.synthetic.scene import TEX

WOODS = [(180, 130, 80), (150, 100, 60), (205, 170, 120), (120, 80, 50), (190, 150, 110)]
PAINTS = [
    (225, 220, 205),
    (200, 215, 225),
    (215, 225, 200),
    (235, 225, 200),
    (210, 200, 215),
    (190, 200, 190),
]
BOOKS = [
    (160, 30, 30),
    (30, 60, 140),
    (40, 120, 60),
    (220, 180, 50),
    (90, 40, 110),
    (230, 230, 220),
    (40, 40, 40),
]


def power_noise(
    rng: np.random.Generator,
    beta: float = 2.0,
    aniso: tuple[float, float] = (1.0, 1.0),
    size: int = TEX,
) -> np.ndarray:
    """Tileable power-law noise ``(size, size)`` float32, zero mean, unit std (spectrum ~
    f^-beta)."""
    fy = np.fft.fftfreq(size)[:, None] * aniso[1]
    fx = np.fft.rfftfreq(size)[None, :] * aniso[0]
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    spec = f ** (-beta / 2) * (rng.standard_normal(f.shape) + 1j * rng.standard_normal(f.shape))
    spec[0, 0] = 0
    n = np.fft.irfft2(spec, s=(size, size))
    return ((n - n.mean()) / (n.std() + 1e-12)).astype(np.float32)


def _ramp(t: np.ndarray, colours) -> np.ndarray:
    """Maps ``t`` in [0, 1] through evenly spaced RGB ``colours`` -> float32 ``(..., 3)``."""
    colours = np.asarray(colours, np.float32)
    xs = np.linspace(0, 1, len(colours))
    t = np.clip(t, 0, 1)
    return np.stack([np.interp(t, xs, colours[:, c]) for c in range(3)], axis=-1).astype(np.float32)


def to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0, 255).astype(np.uint8)


def jitter(rng, colour, amount=0.08) -> np.ndarray:
    """``colour`` with random brightness (relative std ``amount``) and a third as much hue
    change."""
    gain = (1 + amount * rng.standard_normal()) * (1 + amount / 3 * rng.standard_normal(3))
    return np.clip(np.asarray(colour, np.float32) * gain, 0, 255)


def add_grain(rng, img, amount=0.05, beta=1.0):
    return img * (1 + amount * power_noise(rng, beta)[..., None])


def tex_plaster(rng, base, contrast=0.06):
    n = 0.7 * power_noise(rng, 2.6) + 0.3 * power_noise(rng, 1.2)
    return to_u8(np.asarray(base, np.float32) * (1 + contrast * n[..., None]))


def tex_concrete(rng, grey=150):
    n = 0.6 * power_noise(rng, 2.2) + 0.4 * power_noise(rng, 0.8)
    img = _ramp(0.5 + 0.14 * n, [(grey * 0.7,) * 3, (grey,) * 3, (grey * 1.2,) * 3])
    img = np.ascontiguousarray(img)
    for _ in range(260):  # pores
        x, y = rng.integers(0, TEX, 2)
        cv2.circle(img, (int(x), int(y)), int(rng.integers(1, 4)), (grey * 0.45,) * 3, -1)
    return to_u8(img)


def tex_wood(rng, base, planks=8, seam=0.45):
    """Floor boards / table tops: rows of planks, grain along x, dark seams."""
    grain = power_noise(rng, 2.0, aniso=(10.0, 1.0))
    fine = power_noise(rng, 1.0, aniso=(6.0, 1.0))
    img = np.zeros((TEX, TEX, 3), np.float32)
    edges = np.linspace(0, TEX, planks + 1).astype(int)
    for r in range(planks):
        r0, r1 = edges[r], edges[r + 1]
        cuts = np.sort(rng.integers(0, TEX, 2))
        for a, b in [(0, cuts[0]), (cuts[0], cuts[1]), (cuts[1], TEX)]:
            col = jitter(rng, base, 0.12)
            img[r0:r1, a:b] = col * (
                1 + 0.16 * grain[r0:r1, a:b, None] + 0.06 * fine[r0:r1, a:b, None]
            )
        img[r0 : r0 + 2] *= seam
        for c in cuts:
            img[r0:r1, max(c - 1, 0) : c + 1] *= seam
    return to_u8(img)


def tex_tiles(rng, n, colours, grout=(200, 200, 195), grout_px=4, vary=0.06):
    img = np.zeros((TEX, TEX, 3), np.float32)
    e = np.linspace(0, TEX, n + 1).astype(int)
    for i in range(n):
        for j in range(n):
            col = jitter(rng, colours[rng.integers(len(colours))], vary)
            img[e[i] : e[i + 1], e[j] : e[j + 1]] = col
    img = add_grain(rng, img, 0.05)
    for k in range(n):
        img[e[k] : e[k] + grout_px] = grout
        img[:, e[k] : e[k] + grout_px] = grout
    return to_u8(img)


def tex_checker(rng, n, c1, c2):
    idx = np.arange(TEX) * n // TEX
    mask = (idx[:, None] + idx[None, :]) % 2 == 0
    img = np.where(mask[..., None], np.asarray(c1, np.float32), np.asarray(c2, np.float32))
    return to_u8(add_grain(rng, img, 0.06))


def tex_bricks(rng, rows, cols, base, mortar=(190, 185, 175)):
    img = np.zeros((TEX, TEX, 3), np.float32)
    h, w = TEX // rows, TEX // cols  # rows, cols divide TEX (tileable)
    img[:] = mortar
    for r in range(rows):
        shift = (w // 2) * (r % 2)
        for c in range(cols + 1):
            x0 = c * w - shift
            col = jitter(rng, base, 0.14)
            a, b = max(x0 + 3, 0), min(x0 + w - 3, TEX)
            if b > a:
                img[r * h + 3 : (r + 1) * h - 3, a:b] = col
    return to_u8(add_grain(rng, img, 0.1, 1.4))


def tex_carpet(rng, base, accent=None, pattern=8):
    n = 0.5 * power_noise(rng, 0.4) + 0.5 * power_noise(rng, 2.0)
    img = np.asarray(base, np.float32) * (1 + 0.18 * n[..., None])
    if accent is not None:
        y, x = np.mgrid[0:TEX, 0:TEX] * (pattern / TEX)
        d = np.abs(((x + y) % 1) - 0.5) + np.abs(((x - y) % 1) - 0.5)
        img = np.where(
            (d < 0.12)[..., None], np.asarray(accent, np.float32) * (1 + 0.15 * n[..., None]), img
        )
    return to_u8(img)


def tex_tartan(rng, colours, bands=10):
    def stripes():
        widths = rng.integers(8, 60, bands * 2)
        idx = np.repeat(np.arange(widths.size) % len(colours), widths)
        idx = np.resize(idx, TEX)
        return np.asarray(colours, np.float32)[idx]

    sx, sy = stripes(), stripes()
    img = 0.5 * sx[None, :, :] + 0.5 * sy[:, None, :]
    weave = ((np.arange(TEX)[:, None] + np.arange(TEX)[None, :]) % 4 < 2)[..., None]
    return to_u8(add_grain(rng, img * (0.92 + 0.08 * weave), 0.04))


def tex_marble(rng, base=(235, 232, 225), vein=(90, 90, 100)):
    y, x = np.mgrid[0:TEX, 0:TEX].astype(np.float32)
    turb = power_noise(rng, 2.2)
    t = np.abs(np.sin(2 * np.pi * (x + y) / TEX * 3 + 2.2 * turb))
    v = np.clip((0.25 - t) / 0.25, 0, 1) ** 2
    img = np.asarray(base, np.float32) * (1 + 0.04 * power_noise(rng, 1.0)[..., None])
    return to_u8(img * (1 - v[..., None]) + np.asarray(vein, np.float32) * v[..., None])


def tex_metal(rng, grey=175):
    n = power_noise(rng, 1.6, aniso=(20.0, 1.0))
    y = np.linspace(-1, 1, TEX)[:, None]
    img = grey * (1 + 0.06 * n + 0.05 * np.cos(np.pi * y))
    return to_u8(np.repeat(img[..., None], 3, axis=2))


def tex_ceiling(rng):
    img = np.full((TEX, TEX, 3), 232, np.float32) * (1 + 0.05 * power_noise(rng, 0.7)[..., None])
    img = np.ascontiguousarray(img)
    for _ in range(900):
        x, y = rng.integers(0, TEX, 2)
        cv2.circle(img, (int(x), int(y)), 1, (150, 150, 150), -1)
    for k in range(0, TEX, TEX // 2):
        img[k : k + 5] = (160, 160, 165)
        img[:, k : k + 5] = (160, 160, 165)
    return to_u8(img)


def tex_wallpaper(rng, bg, fg, n=8):
    img = np.zeros((TEX, TEX, 3), np.float32)
    img[:] = bg
    s = TEX // n
    fgc = tuple(float(c) for c in fg)
    for i in range(n):
        for j in range(n):
            cx, cy = j * s + s // 2 + (s // 2 if i % 2 else 0), i * s + s // 2
            for dx in (0, -TEX):
                if (i + j) % 3 == 0:
                    cv2.circle(img, (cx + dx, cy), s // 4, fgc, -1, cv2.LINE_AA)
                else:
                    pts = np.array(
                        [
                            [cx + dx, cy - s // 3],
                            [cx + dx + s // 5, cy],
                            [cx + dx, cy + s // 3],
                            [cx + dx - s // 5, cy],
                        ],
                        np.int32,
                    )
                    cv2.fillPoly(img, [pts], fgc, cv2.LINE_AA)
    return to_u8(add_grain(rng, img, 0.04))


def tex_stripes(rng, colours, vertical=True):
    widths = rng.integers(10, 50, 40)
    idx = np.resize(np.repeat(np.arange(widths.size) % len(colours), widths), TEX)
    band = np.asarray(colours, np.float32)[idx]
    img = band[None, :, :] if vertical else band[:, None, :]
    img = np.broadcast_to(img, (TEX, TEX, 3)).astype(np.float32)
    return to_u8(add_grain(rng, img, 0.05))


def tex_foliage(rng):
    n = power_noise(rng, 1.5)
    leaves = (n > 0.2).astype(np.float32)
    img = _ramp(0.5 + 0.25 * power_noise(rng, 1.0), [(20, 60, 20), (60, 130, 40), (140, 190, 80)])
    return to_u8(img * (0.45 + 0.55 * leaves[..., None]))


def tex_pumpkin(rng):
    x = np.arange(TEX, dtype=np.float32)[None, :]
    ribs = 0.5 + 0.5 * np.cos(2 * np.pi * x * 10 / TEX)
    n = power_noise(rng, 1.8)
    img = _ramp(
        np.broadcast_to(0.25 + 0.6 * ribs + 0.08 * n, (TEX, TEX)),
        [(150, 60, 10), (235, 120, 25), (250, 165, 60)],
    )
    return to_u8(img)


def tex_skin(rng, base):
    n = 0.7 * power_noise(rng, 2.5) + 0.3 * power_noise(rng, 0.9)
    img = np.asarray(base, np.float32) * (1 + 0.09 * n[..., None])
    img = np.ascontiguousarray(img)
    for _ in range(120):
        x, y = rng.integers(0, TEX, 2)
        cv2.circle(
            img,
            (int(x), int(y)),
            int(rng.integers(2, 6)),
            tuple(float(c) for c in np.asarray(base) * 0.8),
            -1,
        )
    return to_u8(img)


def tex_lamp(rng):
    img = np.full((TEX, TEX, 3), 255, np.float32)
    for k in range(0, TEX, TEX // 4):
        img[k : k + 10] = 200
        img[:, k : k + 10] = 200
    return to_u8(img)


def tex_plain(rng, base, contrast=0.05):
    return to_u8(np.asarray(base, np.float32) * (1 + contrast * power_noise(rng, 1.4)[..., None]))
