"""Pixel quantities: stated once at the paper's 640-wide scale, used at ``data.image_size``.

A profile file states every pixel radius and threshold at the paper's 480x640 input (the values
the paper and the official code give). :func:`scale_pixels`, called by
:func:`mincd_bench.config.load_config` and nowhere else, turns each into its value at the run's
image width ``W`` (``data.image_size`` is ``[H, W]``): the intrinsics are resized with the image,
so a pixel distance scales with the focal length, ``f ~ W``. A value given on the command line
(``--set KEY=VALUE``) is the value the run uses, at its own image size, and is left as given; the
resolved config (and a run's record) holds the values in use.

=================================  =================  ===========================================
key                                law                paper (640 wide) -> cpu (160) / smoke (64)
=================================  =================  ===========================================
``data.matching_radius_2d``        ``v * W / 640``    8 -> 2 / 2 px (smoke states 20, below)
``eval.ransac_reprojection_px``    ``v * W / 640``    8 -> 2 / 0.8 px
``loss.fine.positive_radius_2d``   ``v * W / 640``    8 -> 2 / 0.8 px
``loss.fine.negative_radius_2d``   ``v * W / 640``    12 -> 3 / 1.2 px
``mincd.tau_px2``                  ``v * (W/640)^2``  5 -> 0.3125 / 0.05 px^2 (Eq. 17: tau =
                                                      (f RR / d_max)^2)
``mincd.metric_radius_px``         ``v * W / 640``    3 -> 0.75 / 0.3 px
``mincd.official_key_disks_px``    ``v * W / 640``    [1, 3] -> [0.25, 0.75] / [0.1, 0.3] px, each
``mincd.min_distance_px``          ``v * W / 640``    null (spacing from H, W and the count) stays
                                                      null
``oracle.noise_px``                ``v * W / 640``    0 stays 0 (the tables' noise is a ``--set``)
=================================  =================  ===========================================

A profile may state its own value, at 640 wide like every profile value: smoke states
``data.matching_radius_2d: 20`` (2 px at its 64), as the paper's 8 px would be 0.8 px there, under a
pixel: no image patch would reach a coarse positive's 0.3 overlap (0.25 at most on the pair of
tests/models/test_matr.py) and the coarse loss would be 0. Not pixel quantities here:
``model.matching.patch_pixel_stride`` (which pixels of a patch take part, a sampling pattern), the
patch and token grids (set per profile: they must divide the image), ``bpnp.ransac_threshold``
(normalised image coordinates). The products are exact
fractions rounded once (:class:`fractions.Fraction`), so the cpu values are the paper's / 4 and
/ 16 to the bit.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from fractions import Fraction
from typing import Any

from mincd_bench.errors import InputError

# the paper's input width (480x640): the scale every profile file states pixels at
REFERENCE_WIDTH = 640

# dotted key -> the power of W / 640 its value scales with (1: a distance in px; 2: a squared one).
PIXEL_KEYS: dict[str, int] = {
    "data.matching_radius_2d": 1,
    "eval.ransac_reprojection_px": 1,
    "loss.fine.positive_radius_2d": 1,
    "loss.fine.negative_radius_2d": 1,
    "mincd.tau_px2": 2,
    "mincd.metric_radius_px": 1,
    "mincd.official_key_disks_px": 1,
    "mincd.min_distance_px": 1,
    "oracle.noise_px": 1,
}

SET_NOTE = (
    f"a pixel key's --set value is px at the run's data.image_size; profile files state it at "
    f"{REFERENCE_WIDTH} wide"
)


def _scaled(value: Any, factor: Fraction) -> Any:
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    if value is None or not math.isfinite(
        value
    ):  # null = derived elsewhere; inf: no limit at any size
        return value
    return float(Fraction(value) * factor)


def _covered(dotted: str, given: Iterable[str]) -> bool:
    """``dotted`` was set on the command line, itself or a section above it."""
    return any(dotted == g or dotted.startswith(g + ".") for g in given)


def scale_pixels(cfg: dict, given: Iterable[str], where: str) -> dict:
    """``cfg`` (pixel keys at 640 wide) with each :data:`PIXEL_KEYS` value at ``data.image_size``'s
    width; keys in ``given`` (dotted, set by ``--set``: already at the run's size) and keys the
    config lacks are left alone. ``where`` names the profile in the error of a bad image size."""
    given = tuple(given)
    size = cfg.get("data", {}).get("image_size") if isinstance(cfg.get("data"), dict) else None
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in size)
    ):
        raise InputError(
            f"{where}: data.image_size",
            f"expected [H, W], two whole numbers > 0 (the pixel radii scale with W), found {size}",
        )
    ratio = Fraction(size[1], REFERENCE_WIDTH)
    out = copy.deepcopy(cfg)
    for dotted, power in PIXEL_KEYS.items():
        *path, key = dotted.split(".")
        node = out
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and key in node and not _covered(dotted, given):
            node[key] = _scaled(node[key], ratio**power)
    return out
