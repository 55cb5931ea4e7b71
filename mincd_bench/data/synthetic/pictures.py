"""One-off pictures, ``(TEX, TEX, 3)`` uint8 RGB: posters, screens, labels, book spines, boards,
keyboards, boxes, doors, windows and rugs; shapes and random lettering drawn with OpenCV.

What makes a view recognisable: each ``Layout.unique`` picture appears once in a scene.
"""

from __future__ import annotations

import math
import string

import cv2
import numpy as np

from mincd_bench.data.synthetic.scene import TEX
from mincd_bench.data.synthetic.textures import add_grain, jitter, power_noise, to_u8


def _put_text(img, text, org, font, scale, colour, thickness=1):
    """``cv2.putText`` onto a float32 image (OpenCV only draws text on 8-bit images)."""
    (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
    x0, y0 = max(int(org[0]) - thickness - 2, 0), max(int(org[1]) - th - thickness - 2, 0)
    x1 = min(int(org[0]) + tw + thickness + 2, img.shape[1])
    y1 = min(int(org[1]) + base + thickness + 2, img.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.putText(
        mask, text, (int(org[0]) - x0, int(org[1]) - y0), font, scale, 255, thickness, cv2.LINE_AA
    )
    m = (mask.astype(np.float32) / 255.0)[..., None]
    roi = img[y0:y1, x0:x1]
    roi *= 1 - m
    roi += m * np.asarray(colour, np.float32)


def _letters(rng, k):
    return "".join(rng.choice(list(string.ascii_uppercase + string.digits + "  "), k))


def _text_lines(rng, img, x0, y0, x1, y1, colour, size=0.6, spacing=22):
    y = y0 + spacing
    while y < y1:
        k = int(rng.integers(4, 18))
        _put_text(
            img,
            _letters(rng, k),
            (int(x0), int(y)),
            cv2.FONT_HERSHEY_SIMPLEX,
            size,
            tuple(float(c) for c in colour),
            2,
        )
        y += spacing * float(rng.uniform(0.9, 1.6))


def tex_poster(rng):
    """A unique picture: gradient background, random shapes, a title and text lines."""
    c1, c2 = rng.uniform(30, 230, 3), rng.uniform(30, 230, 3)
    t = np.linspace(0, 1, TEX, dtype=np.float32)[:, None, None]
    img = np.ascontiguousarray(
        np.broadcast_to(c1 * (1 - t) + c2 * t, (TEX, TEX, 3)).astype(np.float32)
    )
    for _ in range(int(rng.integers(6, 14))):
        col = tuple(float(c) for c in rng.uniform(0, 255, 3))
        kind = rng.integers(4)
        p = rng.integers(0, TEX, 2)
        if kind == 0:
            q = p + rng.integers(40, 220, 2)
            cv2.rectangle(img, tuple(int(v) for v in p), tuple(int(v) for v in q), col, -1)
        elif kind == 1:
            cv2.circle(
                img, tuple(int(v) for v in p), int(rng.integers(20, 120)), col, -1, cv2.LINE_AA
            )
        elif kind == 2:
            pts = rng.integers(0, TEX, (3, 2)).astype(np.int32)
            cv2.fillPoly(img, [pts], col, cv2.LINE_AA)
        else:
            q = rng.integers(0, TEX, 2)
            cv2.line(
                img,
                tuple(int(v) for v in p),
                tuple(int(v) for v in q),
                col,
                int(rng.integers(3, 14)),
                cv2.LINE_AA,
            )
    ink = (20, 20, 20) if img.mean() > 120 else (240, 240, 240)
    _put_text(img, _letters(rng, 6), (30, 80), cv2.FONT_HERSHEY_DUPLEX, 2.0, ink, 4)
    _text_lines(rng, img, 30, 380, 480, 500, ink, 0.7, 26)
    cv2.rectangle(img, (0, 0), (TEX - 1, TEX - 1), (245, 245, 240), 10)
    return to_u8(add_grain(rng, img, 0.03))


def tex_screen(rng):
    """A unique monitor screen: desktop colour, windows with title bars and text."""
    img = np.zeros((TEX, TEX, 3), np.float32)
    img[:] = rng.uniform(20, 120, 3)
    for _ in range(int(rng.integers(2, 5))):
        x0, y0 = rng.integers(0, TEX - 200, 2)
        x1, y1 = x0 + rng.integers(150, 330), y0 + rng.integers(120, 300)
        cv2.rectangle(img, (int(x0), int(y0)), (int(x1), int(y1)), (235, 235, 235), -1)
        bar = tuple(float(c) for c in rng.uniform(40, 200, 3))
        cv2.rectangle(img, (int(x0), int(y0)), (int(x1), int(y0) + 22), bar, -1)
        _text_lines(rng, img, x0 + 8, y0 + 24, x1 - 8, y1 - 6, (30, 30, 30), 0.5, 18)
    cv2.rectangle(img, (0, TEX - 30), (TEX, TEX), (40, 40, 48), -1)
    return to_u8(img)


def tex_spines(rng, palette):
    """Book spines: vertical bands of colours with title bars and letters (tileable in x)."""
    img = np.zeros((TEX, TEX, 3), np.float32)
    x = 0
    while x < TEX:
        w = int(rng.integers(18, 48))
        col = jitter(rng, palette[rng.integers(len(palette))], 0.2)
        img[:, x : x + w] = col
        for y in rng.integers(20, TEX - 20, 3):
            img[int(y) : int(y) + 6, x : x + w] = 255 - col
        _put_text(
            img,
            _letters(rng, 2),
            (x + 2, int(rng.integers(200, 400))),
            cv2.FONT_HERSHEY_PLAIN,
            1.0,
            tuple(float(c) for c in (255 - col)),
            1,
        )
        img[:, x : x + 2] *= 0.5
        x += w
    return to_u8(add_grain(rng, img, 0.05))


def tex_label(rng):
    """Can / jar labels: bands, a large word and a logo circle (wraps once around)."""
    img = np.zeros((TEX, TEX, 3), np.float32)
    img[:] = rng.uniform(20, 240, 3)
    for _ in range(3):
        y = int(rng.integers(0, TEX - 40))
        img[y : y + int(rng.integers(15, 70))] = rng.uniform(0, 255, 3)
    ink = tuple(float(c) for c in rng.uniform(0, 255, 3))
    _put_text(img, _letters(rng, 4), (40, 300), cv2.FONT_HERSHEY_DUPLEX, 3.2, ink, 8)
    cv2.circle(
        img, (400, 150), 60, tuple(float(c) for c in rng.uniform(0, 255, 3)), -1, cv2.LINE_AA
    )
    return to_u8(img)


def tex_cardboard(rng):
    base = np.array([176, 134, 88], np.float32)
    img = base * (
        1 + 0.08 * power_noise(rng, 1.8)[..., None] + 0.04 * power_noise(rng, 0.6)[..., None]
    )
    img = np.ascontiguousarray(img)
    img[230:282] = (205, 180, 140)  # tape
    _put_text(img, _letters(rng, 5), (60, 140), cv2.FONT_HERSHEY_SIMPLEX, 2.0, (60, 40, 30), 5)
    _put_text(img, "^ ^", (300, 420), cv2.FONT_HERSHEY_SIMPLEX, 2.2, (60, 40, 30), 5)
    return to_u8(img)


def tex_door(rng, base):
    """Cabinet / room door: panel frames, a handle and grain (one tile = one door)."""
    img = np.asarray(base, np.float32) * (
        1 + 0.08 * power_noise(rng, 2.0, aniso=(1.0, 8.0))[..., None]
    )
    img = np.ascontiguousarray(img)
    dark = tuple(float(c) for c in np.asarray(base) * 0.55)
    cv2.rectangle(img, (8, 8), (TEX - 8, TEX - 8), dark, 6)
    cv2.rectangle(img, (60, 60), (TEX - 60, TEX // 2 - 20), dark, 4)
    cv2.rectangle(img, (60, TEX // 2 + 20), (TEX - 60, TEX - 60), dark, 4)
    cv2.circle(img, (TEX - 40, TEX // 2), 14, (60, 60, 60), -1, cv2.LINE_AA)
    return to_u8(img)


def tex_whiteboard(rng):
    img = np.full((TEX, TEX, 3), 245, np.float32) * (1 + 0.01 * power_noise(rng, 2.0)[..., None])
    img = np.ascontiguousarray(img)
    for _ in range(int(rng.integers(4, 9))):
        pts = np.cumsum(rng.normal(0, 14, (int(rng.integers(8, 30)), 2)), axis=0) + rng.integers(
            60, 450, 2
        )
        col = [(200, 30, 30), (30, 30, 200), (20, 20, 20), (30, 140, 40)][rng.integers(4)]
        cv2.polylines(img, [pts.astype(np.int32)], False, col, 3, cv2.LINE_AA)
    _text_lines(rng, img, 40, 30, 470, 200, (30, 30, 160), 0.8, 34)
    cv2.rectangle(img, (0, 0), (TEX - 1, TEX - 1), (170, 170, 175), 12)
    return to_u8(img)


def tex_keyboard(rng):
    img = np.full((TEX, TEX, 3), 40, np.float32)
    k = TEX // 16
    for i in range(0, TEX, k):
        for j in range(0, TEX, k):
            cv2.rectangle(img, (j + 3, i + 3), (j + k - 3, i + k - 3), (200, 200, 205), -1)
            _put_text(
                img,
                _letters(rng, 1),
                (j + 8, i + k - 9),
                cv2.FONT_HERSHEY_PLAIN,
                1.0,
                (30, 30, 30),
                1,
            )
    return to_u8(img)


def tex_window(rng):
    """Emissive window: sky gradient, a tree line, mullions."""
    t = np.linspace(0, 1, TEX, dtype=np.float32)[:, None, None]
    sky = (
        np.array([170, 200, 245], np.float32) * (1 - t) + np.array([235, 240, 250], np.float32) * t
    )
    img = np.ascontiguousarray(np.broadcast_to(sky, (TEX, TEX, 3)).astype(np.float32))
    hills = (330 + 60 * power_noise(rng, 3.0)[0, :]).astype(int)
    for x in range(TEX):
        img[hills[x] :, x] = (70, 110, 60)
    img = add_grain(rng, img, 0.05)
    for k in (0, TEX // 2 - 6):
        img[:, k : k + 12] = (235, 235, 230)
        img[k : k + 12] = (235, 235, 230)
    return to_u8(img)


def tex_rug(rng, c1, c2, c3):
    """A unique rug: border bands and a central medallion over woven noise."""
    img = np.zeros((TEX, TEX, 3), np.float32)
    img[:] = c1
    for k, col in ((20, c2), (50, c3), (70, c2)):
        cv2.rectangle(img, (k, k), (TEX - k, TEX - k), tuple(float(c) for c in col), 8)
    cv2.ellipse(
        img,
        (TEX // 2, TEX // 2),
        (150, 100),
        0,
        0,
        360,
        tuple(float(c) for c in c3),
        -1,
        cv2.LINE_AA,
    )
    cv2.ellipse(
        img, (TEX // 2, TEX // 2), (90, 55), 0, 0, 360, tuple(float(c) for c in c2), -1, cv2.LINE_AA
    )
    for a in range(0, 360, 30):
        p = (
            int(TEX / 2 + 190 * math.cos(math.radians(a))),
            int(TEX / 2 + 160 * math.sin(math.radians(a))),
        )
        cv2.circle(img, p, 16, tuple(float(c) for c in c3), -1, cv2.LINE_AA)
    return to_u8(add_grain(rng, img, 0.12, 0.3))
