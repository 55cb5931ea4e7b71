"""The fine level learns: MATR on the cpu profile memorises one real 7-Scenes pair.

A regression test of learning itself (model, losses, optimiser): a change that stops the
pixel-point features from learning leaves IR near 0 here. Measured when written (2026-12-16, 2
cores): this test, IR 0.000 -> 0.665 after 400 steps; the same pair with neighbour limits calibrated
on all 23 train clouds of the mini set: IR 0.18 / 0.34 / 0.51 / 0.64 after 100 / 200 / 300 / 400
steps. Fixed step count, no timing. ~3-5 min on 2 cores.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

MINI = Path(__file__).resolve().parents[3] / "shared" / "data" / "7scenes-redkitchen-mini"
STEPS = 400


@pytest.mark.skipif(not MINI.is_dir(), reason=f"real 7-Scenes mini data not found at {MINI}")
def test_matr_memorises_one_real_pair_to_ir_half(tmp_path):
    from mincd_bench.config import load_config
    from mincd_bench.data.pairs import Collate, PairDataset
    from mincd_bench.data.prepare import PrepareOptions, prepare_dataset
    from mincd_bench.data.prepared import load_pairs
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.metrics.registration import evaluate_pair
    from mincd_bench.models.pyramid import calibrate_neighbor_limits, pyramid_params

    seq = tmp_path / "raw" / "redkitchen" / "seq-01"
    seq.mkdir(parents=True)
    os.symlink(MINI / "redkitchen" / "camera-intrinsics.txt", seq.parent / "camera-intrinsics.txt")
    for i in range(0, 50, 2):  # the first fragment: 25 frames, image = frame 24
        for kind in ("color.jpg", "depth.png", "pose.txt"):
            os.symlink(
                MINI / "redkitchen" / "seq-01" / f"frame-{i:06d}.{kind}",
                seq / f"frame-{i:06d}.{kind}",
            )
    prepare_dataset(tmp_path / "raw", tmp_path / "prepared", PrepareOptions(voxel=0.02))
    (pair,) = load_pairs(tmp_path / "prepared", "train")

    torch.manual_seed(0)
    cfg = load_config("cpu", ["train.init=scratch"])
    data = PairDataset(
        [pair], cfg.data, train=False, seed=0
    )  # one fixed point subset: memorisation
    stages, voxel, radius = pyramid_params(cfg.model.point)
    limits = calibrate_neighbor_limits(
        iter([data[0].points.numpy()]),
        stages,
        voxel,
        radius,
        float(cfg.model.point.neighbor_percentile),
    )
    model = MatrMethod(cfg, neighbor_limits=limits)
    batch = Collate(model.sample_transform())([data[0]])
    opt = torch.optim.Adam(
        model.parameters(), lr=float(cfg.train.lr), weight_decay=float(cfg.train.weight_decay)
    )

    def inlier_ratio() -> float:
        model.eval()
        with torch.no_grad():
            out = model(batch)[0]
        model.train()
        return evaluate_pair(
            out.corr_points,
            out.corr_pixels,
            batch.points[0],
            batch.depth[0],
            batch.intrinsics[0],
            batch.cloud_to_camera[0],
            scene=pair.scene,
            pair_id=pair.pair_id,
            ransac_iterations=10,
        ).ir

    before = inlier_ratio()
    for _ in range(STEPS):
        loss = model.compute_losses(model(batch), batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = inlier_ratio()
    print(f"IR {before:.3f} -> {after:.3f} after {STEPS} steps")
    assert before < 0.05
    assert after >= 0.5
