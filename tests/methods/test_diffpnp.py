"""+Diff. PnP: Eq. (4) through the PnP layer on a known pose, gradients to the scores, degenerate
samples, end to end."""

from __future__ import annotations

import copy

import pytest
import torch

from mincd_bench.bench.reporting.records import RunSpec, training_dir
from mincd_bench.bench.running.execute import train_and_test
from mincd_bench.config import load_config
from mincd_bench.data.batch import collate
from mincd_bench.errors import InputError
from mincd_bench.methods import method_class
from mincd_bench.methods.diffpnp import DiffPnPMethod
from mincd_bench.models.matr import MatrOutput
from tests.methods.logs import logged_values
from tests.models.test_matr import synthetic_pair


@pytest.fixture(scope="module")
def cfg():
    return load_config("smoke")


def correspondences_output(
    sample, count: int, noise_px: float = 0.0, seed: int = 0, channels: int = 8
):
    """A MatrOutput holding ``count`` GT correspondences of ``sample`` (pixels + N(0, noise^2))
    whose scores come from learnable unit features (returned as leaves:
    ``(out, img_feats, pcd_feats)``)."""
    g = torch.Generator().manual_seed(seed)
    sel = torch.randperm(sample.corr_indices.numel(), generator=g)[:count]
    pixels = sample.corr_pixels[sel].float() + noise_px * torch.randn(count, 2, generator=g)
    img = torch.randn(count, channels, generator=g).requires_grad_()
    pcd = torch.randn(count, channels, generator=g).requires_grad_()
    scores = 0.5 * (
        (torch.nn.functional.normalize(img, dim=1) * torch.nn.functional.normalize(pcd, dim=1)).sum(
            1
        )
        + 1
    )
    empty = torch.zeros(0)
    out = MatrOutput(
        img_feats_c=empty,
        img_patch_masks=empty,
        patch_grid=None,
        pcd_feats_c=empty,
        pcd_points_c=empty,
        pcd_patch_indices=empty,
        pcd_patch_point_masks=empty,
        pcd_patch_masks=empty,
        img_feats_f=img.t()[:, :, None],
        pcd_feats_f=pcd,
        patch_corr_img=empty,
        patch_corr_pcd=empty,
        patch_corr_distances=empty,
        corr_pixels=pixels,
        corr_points=sample.points[sample.corr_indices[sel]],
        corr_pixel_indices=empty,
        corr_point_indices=sel,
        corr_scores=scores,
    )
    return out, img, pcd


def test_registry_and_config(cfg):
    assert method_class("diffpnp") is DiffPnPMethod
    bad = copy.deepcopy(cfg)
    bad.diffpnp.min_correspondences = 3
    with pytest.raises(InputError, match="diffpnp.min_correspondences"):
        DiffPnPMethod(bad)


def test_pose_loss_zero_at_gt_positive_with_noise_and_gradient_to_scores(cfg):
    method = DiffPnPMethod(cfg)
    sample = synthetic_pair(cfg)
    batch = collate([sample])
    exact, _, _ = correspondences_output(sample, 40)
    losses = method.extra_losses([exact], batch)
    assert (
        losses.logged["pnp_valid"].item() == 1.0
        and losses.logged["pnp_correspondences"].item() == 40
    )
    assert losses.added["pose_loss"].item() < 1e-8  # exact correspondences: T_hat = T

    noisy, img, pcd = correspondences_output(sample, 40, noise_px=1.0)
    losses = method.extra_losses([noisy], batch)
    assert losses.added["pose_loss"].item() > 1e-8
    losses.added["pose_loss"].backward()
    for leaf in (img, pcd):
        assert torch.isfinite(leaf.grad).all() and leaf.grad.abs().sum() > 0
    # the implicit gradient matches a finite difference of the loss along the gradient direction
    with torch.no_grad():
        direction = img.grad / img.grad.norm()
    eps = 1e-3
    values = []
    for sign in (1, -1):
        shifted, _, _ = correspondences_output(sample, 40, noise_px=1.0)
        with torch.no_grad():
            feats = img + sign * eps * direction
            shifted.corr_scores = 0.5 * (
                (
                    torch.nn.functional.normalize(feats, dim=1)
                    * torch.nn.functional.normalize(pcd, dim=1)
                ).sum(1)
                + 1
            )
        values.append(method.extra_losses([shifted], batch).added["pose_loss"].item())
    numeric = (values[0] - values[1]) / (2 * eps)
    assert numeric == pytest.approx(img.grad.norm().item(), rel=0.05)


@pytest.mark.parametrize("count", [0, 3])
def test_too_few_correspondences_give_zero_with_graph(cfg, count):
    method = DiffPnPMethod(cfg)
    sample = synthetic_pair(cfg)
    out, img, pcd = correspondences_output(sample, count)
    losses = method.extra_losses([out], collate([sample]))
    assert losses.added["pose_loss"].item() == 0.0 and losses.added["pose_loss"].requires_grad
    assert losses.logged["pnp_valid"].item() == 0.0
    losses.added["pose_loss"].backward()
    assert img.grad is not None and torch.isfinite(img.grad).all() and img.grad.abs().sum() == 0


def test_non_converged_and_degenerate_samples_add_zero(cfg):
    sample = synthetic_pair(cfg)
    batch = collate([sample, sample])
    capped = copy.deepcopy(cfg)
    capped.diffpnp.max_iterations = 1  # LM cannot converge in one step: status MAX_ITERATIONS
    method = DiffPnPMethod(capped)
    noisy, img, _ = correspondences_output(sample, 30, noise_px=2.0)
    collinear, _, _ = correspondences_output(sample, 30)
    collinear.corr_points = (
        torch.linspace(0, 1, 30)[:, None] * torch.tensor([[0.1, 0.2, 0.3]]) + 1.0
    )
    losses = method.extra_losses([noisy, collinear], batch)
    assert losses.added["pose_loss"].item() == 0.0 and losses.logged["pnp_valid"].item() == 0.0
    losses.added["pose_loss"].backward()
    assert torch.isfinite(img.grad).all()
    # with the default cap the noisy sample converges; the collinear one still adds nothing
    losses = DiffPnPMethod(cfg).extra_losses([noisy, collinear], batch)
    assert losses.logged["pnp_valid"].item() == 0.5
    assert torch.isfinite(losses.added["pose_loss"]) and losses.added["pose_loss"].item() > 0


def test_max_correspondences_and_start_epoch(cfg):
    sample = synthetic_pair(cfg)
    batch = collate([sample])
    out, _, _ = correspondences_output(sample, 40, noise_px=1.0)
    small = copy.deepcopy(cfg)
    small.diffpnp.max_correspondences = 10
    assert (
        DiffPnPMethod(small).extra_losses([out], batch).logged["pnp_correspondences"].item() == 10
    )
    late = copy.deepcopy(cfg)
    late.diffpnp.start_epoch = 1
    losses = DiffPnPMethod(late).extra_losses([out], batch)  # epoch 0 < start_epoch
    assert (
        losses.added["pose_loss"].item() == 0.0
        and set(losses.added) == {"pose_loss"}
        and not losses.logged
    )


def test_diffpnp_smoke_train_and_test(tiny_prepared, results_dir):
    # untrained fine features rarely pass 0.75: keep every mutual top-1 match so that the PnP layer
    # runs
    spec = RunSpec(
        "diffpnp",
        ("chess",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        seed=0,
        overrides=("train.epochs=2", "diffpnp.start_epoch=1", "model.matching.fine_threshold=0.0"),
    )
    rec = train_and_test(spec, training_dir(spec), progress=False)
    assert rec.spec.method == "diffpnp" and rec.counts.train_steps == 4
    for scene in rec.metrics.values():
        assert scene["pairs"] == 2 and 0.0 <= scene["IR"] <= 1.0
    # the pose loss is on from epoch 1 only: the best checkpoint is epoch 1's
    assert rec.selection["epoch"] == 1 and rec.selection["eligible_from"] == 1
    train_dir = training_dir(spec)
    pose = logged_values(train_dir, "train/pose_loss_step")
    assert pose[0] == 0.0 and pose[1] > 0.0  # off in epoch 0, computed in epoch 1
    assert logged_values(train_dir, "train/pnp_valid_step") == [1.0]
    total = logged_values(train_dir, "train/loss_step")
    parts = [logged_values(train_dir, f"train/{k}_step") for k in ("coarse_loss", "fine_loss")]
    # Eq. (4): the total is MATR's losses plus alpha (1) x the pose loss, step by step
    assert total == pytest.approx(
        [parts[0][i] + parts[1][i] + pose[i] for i in range(2)], rel=1e-6, abs=1e-6
    )
