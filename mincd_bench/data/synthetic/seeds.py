"""The renderer's random streams: each is a ``numpy`` generator keyed by numbers and names (a name
enters as its CRC-32), never by state, so the same seed gives the same bytes in any process.

Keys: a scene ``[seed, crc(style), scene index]``
(:func:`~mincd_bench.data.synthetic.styles.build_scene`), each texture
``[draw from the scene's generator, crc(texture name)]``, a sequence's camera loop
``[seed, crc(style), crc(scene), sequence, 17]``, the fixed sensor-noise images
``[crc(style), crc(scene), W, H]`` and a frame's sensor noise :func:`frame_rng`.
"""

from __future__ import annotations

import zlib

import numpy as np


def crc(text: str) -> int:
    """CRC-32 of ``text``: how a name enters a seed (the same in every process, unlike ``hash``)."""
    return zlib.crc32(text.encode())


def frame_rng(
    seed: int, dataset: str, scene: str, sequence: int, frame: int
) -> np.random.Generator:
    """The generator of one frame's sensor noise (frame ``frame`` of 1-based ``sequence``)."""
    return np.random.default_rng([seed, crc(dataset), crc(scene), sequence, frame])
