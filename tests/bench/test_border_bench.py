"""benchmarks/border.py's geometry: distance of a pixel to the image border, border patches."""

from __future__ import annotations

import numpy as np

from tests.scripts import load_script


def _border():
    return load_script("benchmarks/border.py", "border_bench")


def test_border_distance_counts_pixels_to_the_nearest_edge():
    border = _border()
    uv = np.array([[0, 5], [159, 60], [80, 119], [80, 60], [3, 116], [156, 2]])
    assert border.border_distance(uv, 120, 160).tolist() == [0, 0, 0, 59, 3, 2]
    # a uniform spread puts 11.3 % of a 120x160 image within 4 px of its border
    v, u = np.divmod(np.arange(120 * 160), 160)
    near = border.border_distance(np.stack([u, v], 1), 120, 160) < border.NEAR_PX
    assert int(near.sum()) == 120 * 160 - 112 * 152


def test_border_patches_are_the_outer_ring_of_every_level():
    border = _border()
    ring = border.border_patches([(3, 4), (2, 2)])
    assert ring.tolist() == [
        True,
        True,
        True,
        True,
        True,
        False,
        False,
        True,
        True,
        True,
        True,
        True,
        True,
        True,
        True,
        True,
    ]
