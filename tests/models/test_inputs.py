"""model.inputs: a paper-input model (RGB + normals) started from MATR's grey/ones state by
expand_trunk gives MATR's outputs at step 0; the widened weights; the config's resolution."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from mincd_bench.config import identity, load_config
from mincd_bench.data.batch import collate
from mincd_bench.data.inputs import LUMINANCE, inputs_record, paper_image, resolve_inputs
from mincd_bench.errors import InputError
from mincd_bench.methods.base import MatrMethod
from mincd_bench.methods.matr_sn import MatrSNMethod
from mincd_bench.methods.mincd import MinCDMethod
from mincd_bench.models.inputs import IMAGE_CONV, POINT_STEM, expand_trunk
from mincd_bench.models.pyramid import PyramidTransform, calibrate_neighbor_limits, pyramid_params
from tests.models.test_matr import synthetic_pair


def _batches(cfg):
    """The same two pairs with the paper's inputs (non-zero normals) and with MATR's: the grey
    image ``image_u8 / 255`` minus its mean, constant-one features."""
    paper = [synthetic_pair(cfg, s, inputs="paper") for s in (0, 1)]
    matr = []
    for s in paper:
        grey = s.image_u8.to(torch.float32) / 255.0
        matr.append(
            dataclasses.replace(
                s, image=(grey - grey.mean())[None], feats=torch.ones(len(s.points), 1)
            )
        )
    stages, voxel, radius = pyramid_params(cfg.model.point)
    limits = calibrate_neighbor_limits([s.points for s in paper], stages, voxel, radius)
    transform = PyramidTransform.from_config(cfg.model.point, limits)
    return collate([transform(s) for s in paper]), collate([transform(s) for s in matr]), limits


def test_a_paper_model_from_the_grey_trunk_gives_the_trunks_outputs_at_step_0():
    cfg = load_config("smoke")
    paper_batch, matr_batch, limits = _batches(cfg)
    assert paper_batch.image.shape[1] == 6 and paper_batch.feats[0].shape[1] == 7
    assert (
        paper_batch.image[:, 3:].abs().sum() > 0 and paper_batch.feats[0][:, 4:].abs().sum() > 0
    )  # normals set
    torch.manual_seed(0)
    matr = MatrMethod(cfg.to_dict(), neighbor_limits=limits).eval()
    torch.manual_seed(1)  # other random weights: every one must come from the trunk
    paper = MatrSNMethod(cfg.to_dict(), neighbor_limits=limits).eval()
    assert paper.cfg.model.inputs == "paper" and paper.cfg.model.image.in_channels == 6
    paper.model.load_state_dict(
        expand_trunk(matr.model.state_dict(), paper.model.state_dict()), strict=True
    )
    with torch.no_grad():
        want, got = matr(matr_batch), paper(paper_batch)
    assert len(want) == len(got) == 2
    for a, b in zip(want, got, strict=True):
        torch.testing.assert_close(b.img_feats_c, a.img_feats_c, atol=1e-5, rtol=0)
        torch.testing.assert_close(b.pcd_feats_c, a.pcd_feats_c, atol=1e-5, rtol=0)
        torch.testing.assert_close(b.img_feats_f, a.img_feats_f, atol=1e-5, rtol=0)
        torch.testing.assert_close(b.pcd_feats_f, a.pcd_feats_f, atol=1e-5, rtol=0)
        assert torch.equal(b.patch_corr_img, a.patch_corr_img) and torch.equal(
            b.patch_corr_pcd, a.patch_corr_pcd
        )


def test_the_paper_images_luminance_is_matrs_grey_minus_its_mean():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    gray = np.clip(
        np.round(rgb.astype(np.float64) @ np.asarray(LUMINANCE)) + rng.integers(-2, 3, (5, 7)),
        0,
        255,
    )
    gray = gray.astype(np.uint8)
    image = paper_image(rgb, gray, None)
    assert image.shape == (6, 5, 7) and np.all(image[3:] == 0)
    want = gray / 255.0 - (gray / 255.0).mean()
    np.testing.assert_allclose(
        np.tensordot(np.asarray(LUMINANCE), image[:3], axes=1), want, atol=1e-6, rtol=0
    )


def test_expand_trunk_widens_the_two_input_layers():
    cfg = load_config("smoke")
    torch.manual_seed(0)
    grey = MatrMethod(cfg.to_dict()).model.state_dict()
    target = MatrSNMethod(cfg.to_dict()).model.state_dict()
    out = expand_trunk(grey, target)
    assert {k: tuple(v.shape) for k, v in out.items()} == {
        k: tuple(v.shape) for k, v in target.items()
    }
    image = out[IMAGE_CONV]
    for c, w in enumerate(LUMINANCE):
        assert torch.equal(image[:, c : c + 1], grey[IMAGE_CONV] * w)
    assert torch.equal(image[:, 3:], torch.zeros_like(image[:, 3:]))
    assert torch.equal(
        out[POINT_STEM][:, :1], grey[POINT_STEM]
    )  # (kernel points, in, out): the one first
    assert torch.equal(out[POINT_STEM][:, 1:], torch.zeros_like(out[POINT_STEM][:, 1:]))
    assert all(out[k] is v for k, v in grey.items() if k not in (IMAGE_CONV, POINT_STEM))
    assert (
        expand_trunk(target, target)[IMAGE_CONV] is target[IMAGE_CONV]
    )  # already of the target's widths
    # another profile's model: left to the strict load, which names the mismatch
    other = MatrSNMethod(load_config("cpu").to_dict()).model.state_dict()
    assert expand_trunk(grey, other)[IMAGE_CONV] is grey[IMAGE_CONV]
    wide = dict(
        grey, **{IMAGE_CONV: torch.zeros(grey[IMAGE_CONV].shape[0], 3, *grey[IMAGE_CONV].shape[2:])}
    )
    with pytest.raises(InputError, match="expected MATR's one input channel, found 3"):
        expand_trunk(wide, target)


def test_inputs_resolve_per_method_and_an_old_config_reads_matrs():
    cfg = load_config("smoke").to_dict()
    assert (
        MatrMethod(cfg).cfg.model.inputs is None
        and MatrMethod(cfg).cfg.model.image.in_channels == 1
    )
    mincd = MinCDMethod(cfg).cfg
    assert (mincd.model.inputs, mincd.model.image.in_channels, mincd.model.point.in_channels) == (
        "paper",
        6,
        7,
    )
    assert mincd.data.image_normals == "depth"
    assert inputs_record(mincd) == {
        "model": "paper",
        "image_normals": "depth",
        "line": "inputs paper (RGB + image normals from depth; points RGB + normals "
        "estimated by data prepare, after MATR's constant one)",
    }
    rendered = MinCDMethod(load_config("smoke", ["data.image_normals=rendered"]).to_dict()).cfg
    assert inputs_record(rendered)["image_normals"] == "rendered"
    assert (
        inputs_record(
            MatrMethod(load_config("smoke", ["data.image_normals=rendered"]).to_dict()).cfg
        )["image_normals"]
        == "none"
    )  # MATR's inputs read no normals, whatever the data section says
    matr_inputs = MinCDMethod(load_config("smoke", ["model.inputs=matr"]).to_dict()).cfg
    assert (matr_inputs.model.inputs, matr_inputs.model.image.in_channels) == ("matr", 1)
    # a config saved before model.inputs existed (no key): +MinCD-Net read MATR's inputs then
    old = identity(load_config("smoke"))
    assert "inputs" not in old["model"]
    assert (
        MinCDMethod(old).cfg.model.inputs == "matr"
        and MinCDMethod(old).cfg.model.image.in_channels == 1
    )
    with pytest.raises(
        InputError, match="config model.inputs: expected one of matr, paper or null, found 'rgb'"
    ):
        resolve_inputs(load_config("smoke", ["model.inputs=rgb"]), "mincd")
    with pytest.raises(
        InputError,
        match="config data.image_normals: expected one of none, precomputed, rendered, "
        "depth or null, found 'dsine'",
    ):
        resolve_inputs(load_config("smoke", ["data.image_normals=dsine"]), "mincd")
