"""Starting a ``paper``-input model (:mod:`mincd_bench.data.inputs`) from MATR's grey/ones trunk.

:func:`expand_trunk` widens the trunk's two input layers so that the model gives the trunk's
outputs at step 0: the first image convolution's RGB weights are the grey weights times the
luminance weights (the RGB channels' luminance is MATR's grey minus its mean), its normal weights
zero; the point stem's weights on the constant one are the trunk's, on colour and normals zero.
"""

from __future__ import annotations

import torch

from mincd_bench.data.inputs import LUMINANCE
from mincd_bench.errors import InputError

IMAGE_CONV = "image_backbone.encoder1.0.weight"
POINT_STEM = "point_backbone.stem.conv.weights"


def expand_trunk(
    state: dict[str, torch.Tensor], target: dict[str, torch.Tensor]
) -> dict[str, torch.Tensor]:
    """A grey/ones trunk's ``state`` (MATR's tensors) -> the same for a model whose state dict is
    ``target`` (paper inputs): the first image convolution's RGB weights = grey weights x
    :data:`LUMINANCE`, its normal weights 0; the point stem's weights on the constant one = the
    trunk's, on the colour and normal features 0. Every other tensor as it is, and so is an input
    layer that already has the target's shape or differs from it in more than its input width
    (another profile's trunk: the strict load that follows names the mismatch)."""
    out = dict(state)
    for key, lum in ((IMAGE_CONV, LUMINANCE), (POINT_STEM, None)):
        if key not in state or key not in target or state[key].shape == target[key].shape:
            continue
        src = state[key].to(torch.float32)
        want = target[key].shape
        if src.ndim != len(want) or src.shape[:1] + src.shape[2:] != want[:1] + want[2:]:
            # another model's layer (not only its input width): the strict load names the mismatch
            continue
        if src.shape[1] != 1:
            raise InputError(
                f"trunk {key}", f"expected MATR's one input channel, found {src.shape[1]}"
            )
        grown = torch.zeros(want, dtype=torch.float32)
        if lum is None:  # points: the one first, colour and normals zero
            grown[:, :1] = src
        else:  # image: luminance through the grey weights, normals zero
            for c, w in enumerate(lum):
                grown[:, c : c + 1] = src * w
        out[key] = grown
    return out
