"""The training loss of one smoke step, for every method: MATR's loss plus exactly the terms a
variant adds (``ExtraLosses.added``, in order), and these are the terms the former convention summed
(every returned key ending in ``_loss``), so the loss optimised is the one before
``ExtraLosses``."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from mincd_bench.config import load_config
from mincd_bench.data.inputs import METHOD_INPUTS
from mincd_bench.methods import method_class
from mincd_bench.methods.base import ExtraLosses
from tests.methods.batches import smoke_batch

# method -> (overrides that switch its own terms on at epoch 0, the terms added, the values only
# logged)
METHODS = {
    "matr": ((), (), ()),
    "diffpnp": (("diffpnp.start_epoch=0",), ("pose_loss",), ("pnp_valid", "pnp_correspondences")),
    "bpnp": (
        ("bpnp.warmup_share=0.0",),
        ("bpnp_corr_loss", "bpnp_pose_loss"),
        ("bpnp_rotation", "bpnp_translation", "bpnp_valid", "bpnp_keypoints"),
    ),
    "mincd": (
        ("mincd.warmup_share=0.0",),
        ("key_loss", "chamfer_loss"),
        ("key", "chamfer", "keypoints_2d", "keypoints_3d"),
    ),
}


def _matching(out, batch, i, count=60):
    """The output with point features near the image features at each point's GT pixel and ``count``
    GT correspondences (pixels off by N(0, 0.5^2)): every method's own terms are then non-zero."""
    g = torch.Generator().manual_seed(i)
    img = out.img_feats_f.detach().clone().requires_grad_()
    uv = batch.corr_pixels[i]
    near = img.detach()[:, uv[:, 1], uv[:, 0]].t() + 0.02 * torch.randn(
        uv.shape[0], img.shape[0], generator=g
    )
    pcd = F.normalize(near, dim=1).requires_grad_()
    sel, pix = batch.corr_indices[i][:count], uv[:count]
    scores = 0.5 * ((img[:, pix[:, 1], pix[:, 0]].t() * pcd[sel]).sum(1) + 1)
    return dataclasses.replace(
        out,
        img_feats_f=img,
        pcd_feats_f=pcd,
        corr_pixels=pix.float() + 0.5 * torch.randn(count, 2, generator=g),
        corr_points=batch.points[i][sel],
        corr_pixel_indices=pix[:, 1] * img.shape[2] + pix[:, 0],
        corr_point_indices=sel,
        corr_scores=scores,
    )


@pytest.mark.parametrize("key", list(METHODS))
def test_the_loss_is_matr_plus_the_added_terms(key):
    overrides, added, logged = METHODS[key]
    batch, limits = smoke_batch(METHOD_INPUTS.get(key, "matr"))
    torch.manual_seed(0)
    method = method_class(key)(
        load_config("smoke", list(overrides)).to_dict(), neighbor_limits=limits
    )
    with torch.no_grad():
        outputs = method(batch)
    outputs = [_matching(o, batch, i) for i, o in enumerate(outputs)]
    torch.manual_seed(
        1
    )  # MATR's loss samples: both computations draw the same samples, in the same order
    losses = method.compute_losses(outputs, batch)
    torch.manual_seed(1)
    matr, extra = method.matr_loss(outputs, batch), method.extra_losses(outputs, batch)
    assert isinstance(extra, ExtraLosses)
    assert tuple(extra.added) == added and tuple(extra.logged) == logged
    assert set(extra.added) == {
        k for k in {**extra.added, **extra.logged} if k.endswith("_loss")
    }  # the former rule
    assert all(float(v.detach()) != 0.0 for v in extra.added.values())  # each term takes part
    assert tuple(losses) == (*matr, *added, *logged)
    assert torch.equal(
        losses["loss"], matr["loss"] + sum(extra.added.values()) if added else matr["loss"]
    )
    for name in (*added, *logged):
        assert torch.equal(losses[name], extra.added.get(name, extra.logged.get(name)))
