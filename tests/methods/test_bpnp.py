"""+BPnPNet: config checks, Sinkhorn assignment, losses, end to end."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from mincd_bench.bench.reporting.records import RunSpec, training_dir
from mincd_bench.bench.running.execute import train_and_test
from mincd_bench.config import load_config
from mincd_bench.data.batch import collate
from mincd_bench.errors import InputError
from mincd_bench.geometry.feature_distance import unit_feature_distances
from mincd_bench.methods import method_class
from mincd_bench.methods.bpnp import BPnPMethod
from tests.methods.logs import logged_values
from tests.models.test_bpnp_keypoints import blind_output
from tests.models.test_matr import _batch as _model_batch
from tests.models.test_matr import synthetic_pair


@pytest.fixture(scope="module")
def cfg():
    return load_config("smoke")


def test_registry_and_config_errors(cfg):
    assert method_class("bpnp") is BPnPMethod
    for key, value in (
        ("keypoints", "corners"),
        ("feature_head", "mlp"),
        ("warmup_share", 1.5),
        ("min_keypoints", 3),
    ):
        bad = copy.deepcopy(cfg)
        bad.bpnp[key] = value
        with pytest.raises(InputError, match=f"bpnp.{key}"):
            BPnPMethod(bad)


def test_assignment_is_a_joint_distribution_and_concentrates_on_matches(cfg):
    method = BPnPMethod(cfg)
    sample = synthetic_pair(cfg)
    out, _, _ = blind_output(sample, 30, shared=5.0)
    kp = method.keypoints(out, collate([sample]), 0)
    prob = method.assignment(kp.img_feats, kp.pcd_feats)
    assert prob.shape == (30, 30)
    torch.testing.assert_close(prob.sum(), torch.tensor(1.0), atol=1e-4, rtol=0)
    torch.testing.assert_close(prob.sum(1), torch.full((30,), 1 / 30), atol=1e-4, rtol=0)
    # mass on the (pixel, point) pairs that share features
    pairs = {
        (int(a), int(b))
        for a, b in zip(out.corr_pixel_indices, out.corr_point_indices, strict=False)
    }
    on = sum(
        float(prob[i, j].detach())
        for i, a in enumerate(kp.pixel_indices.tolist())
        for j, b in enumerate(kp.point_indices.tolist())
        if (a, b) in pairs
    )
    assert on > 0.5
    d = unit_feature_distances(kp.img_feats, kp.pcd_feats, eps=0.0, floor=1e-12)
    assert (d >= 0).all() and (d <= 2 + 1e-5).all()


def _extra(cfg, out, sample, **changes):
    cfg = copy.deepcopy(cfg)
    for key, value in changes.items():
        section, name = key.split("__")
        cfg[section][name] = value
    method = BPnPMethod(cfg)
    return method, method.extra_losses([out], collate([sample]))


def test_pose_terms_recover_the_pose_and_send_gradients_to_the_features(cfg):
    sample = synthetic_pair(cfg)
    out, img, pcd = blind_output(sample, 40, shared=5.0)
    _, losses = _extra(cfg, out, sample, bpnp__warmup_share=0.0)
    assert (
        losses.logged["bpnp_valid"].item() == 1.0 and losses.logged["bpnp_keypoints"].item() == 40
    )
    # P puts > 99 % of its mass on GT pairs here: the RANSAC start + LM find the pose
    assert losses.logged["bpnp_rotation"].item() < math.radians(0.5)
    assert losses.logged["bpnp_translation"].item() < 0.01
    assert -1.0 <= losses.added["bpnp_corr_loss"].item() < -0.95
    pose_grads = torch.autograd.grad(losses.added["bpnp_pose_loss"], (img, pcd), retain_graph=True)
    for g in pose_grads:  # the implicit gradient of the declarative layer reaches MATR's features
        assert torch.isfinite(g).all() and g.abs().sum() > 0
    (losses.added["bpnp_corr_loss"] + losses.added["bpnp_pose_loss"]).backward()
    assert torch.isfinite(img.grad).all() and torch.isfinite(pcd.grad).all()


def test_implicit_gradient_matches_finite_differences(cfg):
    sample = synthetic_pair(cfg)
    out, img, pcd = blind_output(sample, 30, shared=2.0, seed=1)
    # no Jacobian clip, so that the layer's gradient is the exact implicit one
    method, losses = _extra(cfg, out, sample, bpnp__warmup_share=0.0, bpnp__max_jacobian_norm=None)
    assert (
        losses.logged["bpnp_valid"].item() == 1.0 and losses.logged["bpnp_rotation"].item() > 1e-4
    )
    (grad,) = torch.autograd.grad(losses.added["bpnp_pose_loss"], pcd)
    direction = grad / grad.norm()
    batch = collate([sample])
    values = []
    for sign in (1, -1):
        shifted = copy.copy(out)
        with torch.no_grad():
            shifted.pcd_feats_f = torch.nn.functional.normalize(
                pcd + sign * 1e-3 * direction, dim=1
            )
        values.append(method.extra_losses([shifted], batch).added["bpnp_pose_loss"].item())
    numeric = (values[0] - values[1]) / 2e-3
    assert numeric == pytest.approx(grad.norm().item(), rel=0.05)


def test_unmatched_keypoints_bias_the_layer_but_stay_finite(cfg):
    # without a dustbin (as BPnPNet) the uniform marginals force the mass of the 20 % keypoints
    # without a partner onto wrong pairs; the weighted angular optimum moves away from the GT
    sample = synthetic_pair(cfg)
    out, img, _ = blind_output(sample, 40, outliers=10, shared=5.0)
    _, losses = _extra(cfg, out, sample, bpnp__warmup_share=0.0)
    assert (
        losses.logged["bpnp_valid"].item() == 1.0 and losses.logged["bpnp_keypoints"].item() == 50
    )
    assert losses.added["bpnp_corr_loss"].item() > -0.8
    assert math.radians(1.0) < losses.logged["bpnp_rotation"].item() <= math.pi / 2
    losses.added["bpnp_pose_loss"].backward()
    assert torch.isfinite(img.grad).all() and img.grad.abs().sum() > 0


def test_warmup_keeps_the_correspondence_term_only(cfg):
    sample = synthetic_pair(cfg)
    out, _, _ = blind_output(sample, 20)
    longer = copy.deepcopy(cfg)
    longer.train.epochs = 4  # pose terms from epoch 2
    method = BPnPMethod(longer)
    assert not method.pose_loss_active()
    losses = method.extra_losses([out], collate([sample]))
    assert "bpnp_pose_loss" not in losses.added and losses.added["bpnp_corr_loss"].requires_grad


@pytest.mark.parametrize("count", [0, 3])
def test_too_few_keypoints_give_zero_with_graph(cfg, count):
    sample = synthetic_pair(cfg)
    out, img, _ = blind_output(sample, count)
    _, losses = _extra(cfg, out, sample, bpnp__warmup_share=0.0)
    for key in ("bpnp_corr_loss", "bpnp_pose_loss"):
        assert losses.added[key].item() == 0.0 and losses.added[key].requires_grad
    assert losses.logged["bpnp_valid"].item() == 0.0
    (losses.added["bpnp_corr_loss"] + losses.added["bpnp_pose_loss"]).backward()
    assert torch.isfinite(img.grad).all() and img.grad.abs().sum() == 0


def test_non_converged_pose_adds_zero_but_keeps_the_correspondence_term(cfg):
    sample = synthetic_pair(cfg)
    out, img, _ = blind_output(sample, 30, outliers=10)
    _, losses = _extra(cfg, out, sample, bpnp__warmup_share=0.0, bpnp__max_iterations=0)
    assert (
        losses.logged["bpnp_valid"].item() == 0.0 and losses.added["bpnp_pose_loss"].item() == 0.0
    )
    assert losses.added["bpnp_corr_loss"].item() != 0.0
    (losses.added["bpnp_corr_loss"] + losses.added["bpnp_pose_loss"]).backward()
    assert torch.isfinite(img.grad).all() and img.grad.abs().sum() > 0


def test_cne_head_trains_with_the_features(cfg):
    sample = synthetic_pair(cfg)
    out, img, _ = blind_output(sample, 30, outliers=5, channels=int(cfg.model.image.fine_channels))
    method, losses = _extra(
        cfg,
        out,
        sample,
        bpnp__warmup_share=0.0,
        bpnp__feature_head="cne",
        bpnp__head_width=16,
        bpnp__head_depth=2,
    )
    (losses.added["bpnp_corr_loss"] + losses.added["bpnp_pose_loss"]).backward()
    head = [p.grad for p in method.head_2d.parameters()] + [
        p.grad for p in method.head_3d.parameters()
    ]
    assert all(g is not None and torch.isfinite(g).all() for g in head)
    assert torch.isfinite(img.grad).all() and img.grad.abs().sum() > 0


def test_patch_keypoints_from_a_real_forward(cfg):
    torch.manual_seed(0)
    patches = copy.deepcopy(cfg)
    patches.bpnp.keypoints = "patches"
    patches.bpnp.max_keypoints = 40
    method = BPnPMethod(patches)
    batch = _model_batch(patches, [0])
    out = method(batch)[0]
    kp = method.keypoints(out, batch, 0)
    m, n = kp.sizes
    assert 4 <= m <= 40 and 4 <= n <= 40
    grid = out.patch_grid
    members = set(
        torch.cat(
            [
                grid.pixel_indices[lv][loc].reshape(-1)
                for lv, _, loc in grid.split(out.patch_corr_img)
            ]
        ).tolist()
    )
    assert set(kp.pixel_indices.tolist()) <= members  # pixels of matched image patches
    nodes = out.pcd_patch_indices[out.patch_corr_pcd][out.pcd_patch_point_masks[out.patch_corr_pcd]]
    assert set(kp.point_indices.tolist()) <= set(nodes.tolist())  # points of matched point patches
    losses = method.extra_losses([out], batch)
    (losses.added["bpnp_corr_loss"] + losses.added["bpnp_pose_loss"]).backward()
    grads = [p.grad for p in method.model.image_backbone.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_bpnp_smoke_train_and_test(tiny_prepared, results_dir):
    # untrained fine features rarely pass 0.75: keep every mutual top-1 match so that the layer runs
    spec = RunSpec(
        "bpnp",
        ("chess",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        seed=0,
        overrides=("train.epochs=2", "model.matching.fine_threshold=0.0"),
    )
    rec = train_and_test(spec, training_dir(spec), progress=False)
    assert rec.spec.method == "bpnp" and rec.counts.train_steps == 4
    for scene in rec.metrics.values():
        assert scene["pairs"] == 2 and 0.0 <= scene["IR"] <= 1.0
    # the pose terms are on from epoch floor(0.5 x 2) = 1: the best checkpoint is epoch 1's
    assert rec.selection["epoch"] == 1 and rec.selection["eligible_from"] == 1
    assert logged_values(training_dir(spec), "val/selection_eligible") == [0.0, 1.0]
    # every step's total is MATR's losses plus the correspondence term; the pose terms appear from
    # epoch 1
    train_dir = training_dir(spec)
    total = logged_values(train_dir, "train/loss_step")
    parts = [
        logged_values(train_dir, f"train/{k}_step")
        for k in ("coarse_loss", "fine_loss", "bpnp_corr_loss")
    ]
    assert len(total) == 2 and all(len(p) == 2 for p in parts)
    pose = logged_values(train_dir, "train/bpnp_pose_loss_step")
    assert len(pose) == 1  # logged in epoch 1 only
    sums = [sum(p[i] for p in parts) + (pose[0] if i == 1 else 0.0) for i in range(2)]
    assert total == pytest.approx(sums, rel=1e-6, abs=1e-6)
    assert all(c > 0 for c in parts[2])  # the correspondence term is active
    kp = logged_values(training_dir(spec), "train/bpnp_keypoints_step")
    assert max(kp) >= 4
