"""+MinCD-Net: schedule, losses in the early-training cases, with matching features, Table 5
metrics, the pose-head test pose, bad configuration, the metrics in the test results, and (slow, ~30
s) train + test end to end on the smoke profile."""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from mincd_bench.bench.reporting.records import RunSpec, training_dir
from mincd_bench.bench.running.execute import train_and_test
from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.methods.mincd import MinCDMethod
from mincd_bench.metrics.extra import ExtraPairMetrics
from mincd_bench.metrics.protocol import RegistrationMetrics
from tests.methods.batches import smoke_batch
from tests.methods.logs import logged_values


def _method(*overrides):
    """A MinCDMethod on the smoke profile (the same MATR weights for every config) and a 2-pair
    batch with its inputs (the paper's: RGB + normals)."""
    batch, limits = smoke_batch("paper")
    torch.manual_seed(0)
    return MinCDMethod(
        load_config("smoke", list(overrides)).to_dict(), neighbor_limits=limits
    ), batch


@functools.lru_cache(maxsize=1)
def _outputs():
    """The untrained model's outputs on the batch (no graph), shared by the tests that replace
    features."""
    m, batch = _method()
    with torch.no_grad():
        return m(batch)


def _matching(out, batch, i):
    """The output with point features copied from the image features at each point's GT pixel
    (synthetic_pair: point j is seen at corr_pixels[j]): a 'trained' pair of feature maps."""
    img = out.img_feats_f.detach().clone().requires_grad_()
    uv = batch.corr_pixels[i]
    pcd = F.normalize(img.detach()[:, uv[:, 1], uv[:, 0]].t() + 0.0, dim=1).requires_grad_()
    return dataclasses.replace(out, img_feats_f=img, pcd_feats_f=pcd)


def test_schedule_and_weights():
    m, _ = _method("train.epochs=20")
    assert m.num_epochs() == 40 and m.warmup_epochs() == 20
    assert m.loss_weights(19) == (0.0, 0.0)
    assert m.loss_weights(20) == (0.2, 1.0e-4)
    m2, _ = _method(
        "train.epochs=3",
        "mincd.epochs_factor=1.0",
        "mincd.warmup_share=0.0",
        "mincd.official_weights=true",
        "mincd.lambda_chamfer=0.0",
    )
    assert m2.num_epochs() == 3 and m2.warmup_epochs() == 0
    assert m2.loss_weights(0) == (1.0, 0.0)  # official lambda_1; a lambda switched off stays off
    assert _method()[0].score_thresholds() == (pytest.approx(math.exp(-0.4)),) * 2
    assert _method("mincd.official_score_thresholds=true")[0].score_thresholds() == (0.40, 0.35)


def test_untrained_and_no_matches_give_zero_losses_with_a_graph():
    m, batch = _method("mincd.warmup_share=0.0", "mincd.keypoint_share=null")  # the paper's s_th
    # untrained features, and the early-training case where MATR found no fine correspondence at all
    empty = torch.zeros(0, dtype=torch.long)
    outputs = [
        dataclasses.replace(
            o,
            img_feats_f=o.img_feats_f.clone().requires_grad_(),
            pcd_feats_f=o.pcd_feats_f.clone().requires_grad_(),
            corr_pixels=torch.zeros(0, 2),
            corr_points=torch.zeros(0, 3),
            corr_pixel_indices=empty,
            corr_point_indices=empty,
            corr_scores=torch.zeros(0),
        )
        for o in _outputs()
    ]
    extra = m.extra_losses(outputs, batch)
    assert extra.logged["keypoints_2d"] > 0
    assert extra.logged["keypoints_3d"] == 0  # random features: no score reaches e^-0.4
    for key in ("key_loss", "chamfer_loss"):
        assert float(extra.added[key].detach()) == 0.0 and extra.added[key].requires_grad
    (extra.added["key_loss"] + extra.added["chamfer_loss"]).backward()
    for o in outputs:
        assert torch.isfinite(o.img_feats_f.grad).all() and torch.isfinite(o.pcd_feats_f.grad).all()
    # no 2D keypoint at all (a flat image): zeros too
    flat = dataclasses.replace(batch, image_u8=torch.full_like(batch.image_u8, 128))
    extra = m.extra_losses(outputs, flat)
    assert extra.logged["keypoints_2d"] == 0 and float(extra.added["key_loss"].detach()) == 0.0
    assert (
        float(extra.added["chamfer_loss"].detach()) == 0.0
        and extra.added["chamfer_loss"].requires_grad
    )


@pytest.mark.parametrize("official", [False, True])
def test_losses_with_matching_features(official):
    flags = [
        f"mincd.official_key_loss={str(official).lower()}",
        f"mincd.official_chamfer={str(official).lower()}",
    ]
    m, batch = _method("mincd.warmup_share=0.0", *flags)
    outputs = [_matching(o, batch, i) for i, o in enumerate(_outputs())]
    extra = m.extra_losses(outputs, batch)
    assert extra.logged["keypoints_3d"] > 0
    assert extra.logged["chamfer"] > 0 and torch.isfinite(extra.logged["chamfer"])
    if official:
        assert extra.logged["key"] > 0  # an MSE
    else:
        assert (
            -1 < extra.logged["key"] < 0
        )  # a negative IoU: some learned keypoints lie in the mask
    lk, lc = m.loss_weights()
    torch.testing.assert_close(extra.added["key_loss"].detach(), lk * extra.logged["key"])
    torch.testing.assert_close(extra.added["chamfer_loss"].detach(), lc * extra.logged["chamfer"])
    # each term on its own reaches both feature maps; L_Chamfer also the pose head, L_key does not.
    # The head's last layer starts at zero (T = I), which blocks L_Chamfer's gradient to the
    # features until a first step has moved it: give it the small weights one step would.
    with torch.no_grad():
        m.pose_head.mlp[-1].weight.normal_(0.0, 1e-3, generator=torch.Generator().manual_seed(0))
    extra = m.extra_losses(outputs, batch)
    for term in ("chamfer_loss", "key_loss"):
        for o in outputs:
            o.img_feats_f.grad = o.pcd_feats_f.grad = None
        m.pose_head.zero_grad(set_to_none=True)
        extra.added[term].backward(retain_graph=True)
        for o in outputs:
            assert o.img_feats_f.grad.abs().sum() > 0 and o.pcd_feats_f.grad.abs().sum() > 0, term
        head_grad = m.pose_head.mlp[-1].weight.grad
        if term == "chamfer_loss":
            assert head_grad.abs().sum() > 0  # L_Chamfer reaches the pose head
        else:
            assert head_grad is None  # L_key does not depend on the head


def test_chamfer_reduction_sum_is_eq11_and_mean_divides_each_direction_by_its_count():
    from mincd_bench.geometry.camera import apply_transform, project

    batch = _method()[1]
    outputs = [_matching(o, batch, i) for i, o in enumerate(_outputs())]
    values = {}
    for reduction in ("sum", "mean"):
        m, _ = _method("mincd.warmup_share=0.0", f"mincd.chamfer_reduction={reduction}")
        _, cd, st = m.sample_losses(outputs[0], batch, 0)
        values[reduction] = float(cd.detach())
    cam = apply_transform(batch.points[0][st.selected].double(), st.pose.detach().double())
    pix, _ = project(cam[cam[:, 2] > 1e-3], batch.intrinsics[0].double())
    d2 = torch.cdist(st.pixels.double(), pix) ** 2
    assert st.selected.numel() > 0 and st.pixels.shape[0] > 0
    assert values["sum"] == pytest.approx(
        float(d2.min(1).values.sum() + d2.min(0).values.sum()), rel=1e-5
    )
    assert values["mean"] == pytest.approx(
        float(d2.min(1).values.mean() + d2.min(0).values.mean()), rel=1e-5
    )


def test_warmup_switches_the_terms_off_in_the_total_loss(monkeypatch):
    """The warm-up acts on the loss that is optimised, not only on loss_weights(): smoke
    train.epochs=2 -> 4 epochs, the first 2 without L_key / L_Chamfer."""
    m, batch = _method("train.epochs=2")
    outputs = [_matching(o, batch, i) for i, o in enumerate(_outputs())]
    for epoch, on in ((0, False), (1, False), (2, True), (3, True)):
        monkeypatch.setattr(MinCDMethod, "current_epoch", property(lambda self, e=epoch: e))
        losses = m.compute_losses(outputs, batch)
        matr = losses["coarse_loss"] + losses["fine_loss"]
        assert (
            float(losses["key"]) != 0.0 and float(losses["chamfer"]) != 0.0
        )  # computed either way
        if on:
            want = matr + 0.2 * losses["key"] + 1e-4 * losses["chamfer"]
        else:
            want = matr
            assert float(losses["key_loss"]) == 0.0 and float(losses["chamfer_loss"]) == 0.0
        torch.testing.assert_close(losses["loss"].detach(), want.detach(), rtol=1e-6, atol=1e-7)


def test_table5_metrics_and_head_pose():
    m, batch = _method(
        "mincd.test_pose=head", "mincd.metric_radius_px=1.5", "mincd.keypoint_share=null"
    )
    with torch.no_grad():
        out = _matching(_outputs()[0], batch, 0)
        values = m.pair_metrics(out, batch, 0)
        assert set(values) == {"key_precision", "key_recall", "key_count"}
        # brute force: learned = score >= e^-0.4 (cdist of the features), GT = point's pixel within
        # 1.5 px of a 2D keypoint (synthetic_pair: every point visible at its integer pixel
        # corr_pixels)
        kp = m.keypoint_pixels(batch, 0)
        f2 = out.img_feats_f[:, kp[:, 1], kp[:, 0]].t()
        learned = torch.exp(-torch.cdist(out.pcd_feats_f, f2).min(1).values) >= math.exp(-0.4)
        gt = (
            torch.cdist(batch.corr_pixels[0].double(), kp.double()).min(1).values <= 1.5
        )  # no pixel at 1.5 px
        hits = int((learned & gt).sum())
        assert 0 < hits < int(learned.sum()) and int(gt.sum()) > 0
        assert values == {
            "key_precision": hits / int(learned.sum()),
            "key_recall": hits / int(gt.sum()),
            "key_count": float(learned.sum()),
        }
        pose = m.estimate_pose(out, batch, 0)
    assert pose.shape == (4, 4)
    torch.testing.assert_close(
        torch.as_tensor(pose), torch.eye(4, dtype=torch.float64)
    )  # untrained head: identity
    m2, _ = _method()
    assert m2.estimate_pose(out, batch, 0) is None  # paper: RANSAC-PnP at test time


def test_bad_configuration_is_an_input_error():
    with pytest.raises(InputError, match="superpoint_weights"):
        _method("mincd.detector=superpoint")
    with pytest.raises(InputError, match="mincd.detector"):
        _method("mincd.detector=orb")
    with pytest.raises(InputError, match="test_pose"):
        _method("mincd.test_pose=epnp")
    with pytest.raises(InputError, match="mincd.chamfer_reduction"):
        _method("mincd.chamfer_reduction=median")


def test_evaluate_merges_table5_metrics_into_the_test_results():
    m, batch = _method(
        "mincd.score_threshold=0.2", "mincd.keypoint_share=null"
    )  # 0.2: untrained scores (~0.25) pass
    m.test_metric = RegistrationMetrics(["box"], 0.1, (0.05, 0.1))
    m.test_extra = ExtraPairMetrics(["box"])
    with torch.no_grad():
        pairs = m._evaluate(batch, m.test_metric, m.test_extra)
    assert len(pairs) == 2 and len(m.test_extra) == 2
    per_scene, mean = m.test_results()
    box = per_scene["box"]
    assert box["pairs"] == 2 and box["key_count"] == 400  # every point passes 0.2
    assert (
        0 <= box["key_precision"] <= 1 and box["key_recall"] == 1.0
    )  # all learned: every GT point found
    assert mean["key_count"] == 400 and "IR" in mean


@pytest.mark.slow
def test_mincd_smoke_train_and_test(tiny_prepared, results_dir):
    spec = RunSpec(
        "mincd",
        ("chess",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        seed=0,
        overrides=("train.epochs=1", "mincd.score_threshold=0.2"),
    )  # 0.2: keypoints pass untrained
    rec = train_and_test(spec, training_dir(spec), progress=False)
    assert (
        rec.counts.epochs == 2 and rec.counts.train_steps == 4
    )  # warm-up epoch + MinCD epoch, 2 steps each
    # the best checkpoint is the one epoch with L_key / L_Chamfer on, never the warm-up (issue 12
    # item 3)
    assert rec.selection == {
        "epoch": 1,
        "eligible_from": 1,
        "epochs": 2,
        "why": "best by validation RR@0.05 (ties: IR, then PIR) among epochs 1..1, the ones with "
        "L_key and L_Chamfer (after the warm-up) on; epochs 0..0 were not eligible",
    }
    assert Path(rec.checkpoint).name == "best.ckpt"
    assert sorted(rec.metrics) == ["chess", "office"]
    for scene in rec.metrics.values():
        assert scene["key_count"] > 0
        assert 0.0 <= scene["key_precision"] <= 1.0 and 0.0 <= scene["IR"] <= 1.0
    for key in ("key_precision", "key_recall", "key_count"):
        assert key in rec.mean
    logs = next((training_dir(spec) / "logs").rglob("metrics.csv")).read_text()
    assert "train/chamfer_loss_step" in logs and "train/keypoints_3d_step" in logs
    key_loss = logged_values(training_dir(spec), "train/key_loss_step")
    assert (
        key_loss[0] == 0.0 and key_loss[1] < 0.0
    )  # warm-up epoch: off; then lambda_1 x a negative IoU


def test_keypoint_share_is_the_k_p_of_l_key_of_table5_and_of_the_per_pair_stats():
    """cpu's mincd.keypoint_share (smoke inherits 0.28): untrained features score far below e^-0.4,
    yet K_P holds round(0.28 x 400) = 112 points of each pair, and L_key, the GT mask's share and
    Table 5 read that one mask."""
    from mincd_bench.losses.keypoint import (
        keypoint_iou_loss,
        keypoint_pixel_distances,
        select_keypoints,
    )

    m, batch = _method("mincd.warmup_share=0.0")
    assert m.keypoint_share() == 0.28
    outputs = [
        dataclasses.replace(
            o,
            img_feats_f=o.img_feats_f.clone().requires_grad_(),
            pcd_feats_f=o.pcd_feats_f.clone().requires_grad_(),
        )
        for o in _outputs()
    ]
    extra = m.extra_losses(outputs, batch)
    assert extra.per_pair["kp_count"] == [112.0, 112.0] and extra.per_pair["kp_share"] == [
        0.28,
        0.28,
    ]
    assert float(extra.logged["keypoints_3d"]) == 112.0
    tau = float(m.cfg.mincd.tau_px2)
    for i, out in enumerate(outputs):
        m._state_cache = None
        st = m.keypoint_state(out, batch, i, with_pose=False)
        assert float(st.scores.max()) < math.exp(-0.4)  # the paper's s_th would leave K_P empty
        assert torch.equal(st.learned, select_keypoints(st.scores, share=0.28))
        d2 = keypoint_pixel_distances(
            st.pixels,
            batch.points[i],
            batch.cloud_to_camera[i],
            batch.intrinsics[i],
            batch.depth[i],
            float(m.cfg.mincd.visibility_tolerance),
        )
        assert extra.per_pair["gt_share"][i] == float((d2 <= tau).sum()) / 400
        want = float(keypoint_iou_loss(st.scores.detach(), d2 <= tau, st.learned))
        assert extra.per_pair["key"][i] == pytest.approx(want, rel=1e-6)
        with torch.no_grad():
            assert m.pair_metrics(out, batch, i)["key_count"] == 112.0
    assert (
        extra.per_pair["key"][0] < 0.0
    )  # pair 0's K_P meets its GT mask (pair 1's 2 GT points lie outside its K_P)
    assert float(extra.logged["key"]) == pytest.approx(sum(extra.per_pair["key"]) / 2, rel=1e-6)


def test_training_summary_counts_the_steps_with_both_losses_live():
    m, _ = _method(
        "train.epochs=1", "mincd.epochs_factor=3.0", "mincd.warmup_share=0.34"
    )  # 3 epochs, warm-up 1
    assert m.own_losses_from() == 1
    nan, inf = float("nan"), float("inf")
    rows = [
        {
            "epoch": e,
            "step": s,
            "key": k,
            "chamfer": c,
            "pair/kp_count": [n],
            "pair/kp_share": [n / 100],
            "pair/gt_share": [g],
        }
        for s, (e, k, c, n, g) in enumerate(
            [
                (0, 0.0, 0.0, 10.0, 0.01),
                (1, -0.2, 50.0, 20.0, 0.02),
                (1, -0.1, nan, 30.0, 0.03),
                (2, -0.3, 30.0, 40.0, 0.04),
                (2, 0.0, inf, 50.0, nan),
            ]
        )
    ]
    out = m.training_summary(rows)
    assert out["steps"] == 5 and out["own_losses_from_epoch"] == 1 and out["own_losses_steps"] == 4
    # own-loss steps 1-4: L_key live on 3 (0 at step 4), L_Chamfer on 2 (NaN at step 2, inf at step
    # 4)
    assert (
        out["key_nonzero_share"],
        out["chamfer_nonzero_share"],
        out["mincd_losses_nonzero_share"],
    ) == (0.75, 0.5, 0.5)
    curves = out["curves"]
    assert curves["epoch"] == [0, 1, 2]
    assert curves["key"] == [0.0, pytest.approx(-0.15), pytest.approx(-0.15)] and curves[
        "chamfer"
    ] == [0.0, 50.0, 30.0]
    assert curves["key_nonzero"] == [0.0, 1.0, 0.5] and curves["chamfer_nonzero"] == [0.0, 0.5, 0.5]
    kp = out["keypoints_3d_per_pair"]
    assert (kp["n"], kp["mean"], kp["min"], kp["q25"], kp["q50"], kp["q75"], kp["max"]) == (
        5,
        30.0,
        10.0,
        20.0,
        30.0,
        40.0,
        50.0,
    )
    assert kp["q05"] == pytest.approx(12.0) and kp["q95"] == pytest.approx(48.0)
    assert out["keypoint_share_per_pair"]["q50"] == 0.3
    gt = out["gt_mask_share_per_pair"]  # the NaN of a pair without the mask is left out
    assert gt["n"] == 4 and gt["mean"] == pytest.approx(0.025) and gt["max"] == 0.04
    assert out["keypoint_rule"] == {"keypoint_share": 0.28}
    assert _method("mincd.keypoint_share=null")[0].training_summary([])["keypoint_rule"] == {
        "score_threshold": pytest.approx(math.exp(-0.4))
    }
    assert m.training_summary([])["mincd_losses_nonzero_share"] is None  # no step: no share
