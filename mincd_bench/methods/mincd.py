"""+MinCD-Net (paper Sec. 3, Eqs. 10-16): MATR + L_key + L_Chamfer through a pose head.

Per sample, on MATR's unit fine features (``img_feats_f``, ``pcd_feats_f``):

1. K_I: 2D keypoints of the grey image (``mincd.detector``, :mod:`mincd_bench.models.keypoints`),
   rounded to pixels (duplicates dropped); ``f_q`` = the fine image feature at each.
2. scores ``s_p = exp(-min_q d(f_q, f_p))`` for every cloud point (Eq. 15); the learned 3D
   keypoints K_P = ``{p : s_p >= s_th}`` (selection without gradient), or with
   ``mincd.keypoint_share`` (the cpu profile) the pair's best-scored share of the cloud
   (docs/mincd-calibration.md).
3. L_key (Eq. 14): negative soft IoU of K_P's scores against the GT overlap mask in P
   (``tau``), :mod:`mincd_bench.losses.keypoint`.
4. pose head (:mod:`mincd_bench.models.pose_head`) on (bearings, f_q) of K_I and (xyz, f_p) of
   K_P -> T; L_Chamfer (Eq. 11) between K_I and pi(T K_P), :mod:`mincd_bench.losses.chamfer`.
5. total (Eq. 16): ``L_corr + lambda_1 L_key + lambda_2 L_Chamfer``, the lambdas 0 during the
   warm-up (the first ``warmup_share`` of ``epochs_factor x train.epochs`` epochs).
   ``chamfer_reduction: mean`` (not the paper's) divides each direction's sum by its keypoint count:
   Eq. 11's sum grows with |K_I| + |K_P| and the squared pixel scale: measured at the paper profile
   on real frames, lambda_2 L_Chamfer was ~2.4e3 x L_corr and its gradient on the shared network
   ~31 x L_corr's (``benchmarks/loss_scale.py``, results/bench/loss_scale-*.md). The paper's ``sum``
   stays the default.

The losses do not use MATR's predicted correspondences, so zero fine matches change nothing;
with no 2D keypoint, or no 3D keypoint passing ``s_th``, a term is exactly 0 with a graph.
At test time the pose is the protocol's RANSAC-PnP (paper); ``mincd.test_pose=head`` scores the
pose head's T instead. Per test pair it adds Table 5's ``key_precision``, ``key_recall`` and
``key_count`` (:mod:`mincd_bench.metrics.keypoints`).

Config ``mincd`` (experiments/profiles/paper.yaml); the official-demo switches:
``official_score_thresholds`` (0.40 on the score for K_P and L_key, 0.35 for the metrics),
``official_weights`` (lambda_1 = 1.0, lambda_2 = 1e-2; a lambda of 0 stays 0),
``official_chamfer`` (mean of unsquared distances; overrides ``chamfer_reduction``),
``official_key_loss`` (MSE of the scores to the disk masks ``official_key_disks_px``),
``pose_head.bearings_only``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mincd_bench.data.batch import Batch
from mincd_bench.errors import InputError
from mincd_bench.losses.chamfer import projected_chamfer_loss
from mincd_bench.losses.keypoint import (
    keypoint_iou_loss,
    keypoint_mse_loss,
    keypoint_pixel_distances,
    keypoint_scores,
    mask_share,
    select_keypoints,
)
from mincd_bench.losses.zero import attached_zero
from mincd_bench.methods.base import ExtraLosses, MatrMethod, distribution
from mincd_bench.metrics.keypoints import keypoint_quality
from mincd_bench.models.keypoints import KeypointDetector
from mincd_bench.models.matr import MatrOutput
from mincd_bench.models.pose_head import PoseHead, bearing_vectors

OFFICIAL_KEYPOINT_THRESHOLD = 0.40  # official demo: score threshold selecting K_P
OFFICIAL_METRIC_THRESHOLD = 0.35  # official demo: score threshold of its precision/recall report
OFFICIAL_LAMBDA_KEY, OFFICIAL_LAMBDA_CHAMFER = 1.0, 1.0e-2
TEST_POSES = ("ransac", "head")
CHAMFER_REDUCTIONS = (
    "sum",
    "mean",
)  # Eq. 11 | each direction's mean (independent of the keypoint counts)
PER_PAIR = (
    "kp_count",
    "kp_share",
    "gt_share",
    "key",
    "chamfer",
)  # extra_losses' per-pair values (training_stats)


def detect_keypoint_pixels(detector: KeypointDetector, image_u8: Tensor) -> Tensor:
    """K_I of a grey ``(H, W)`` uint8 image: ``(M, 2)`` integer (u, v), rounded, clipped, duplicates
    dropped."""
    pts = detector(image_u8.detach().cpu().numpy())
    h, w = image_u8.shape
    uv = np.rint(pts).astype(np.int64).reshape(-1, 2)
    uv[:, 0] = uv[:, 0].clip(0, w - 1)
    uv[:, 1] = uv[:, 1].clip(0, h - 1)
    _, first = np.unique(uv[:, 1] * w + uv[:, 0], return_index=True)
    uv = uv[np.sort(first)]
    return torch.as_tensor(uv, device=image_u8.device)


@dataclass
class KeypointState:
    """MinCD-Net's keypoint quantities of one sample (``M`` 2D keypoints, ``N`` cloud points, ``N0``
    in K_P).

    Attributes:
        pixels: ``(M, 2)`` float K_I (u, v), integer-valued; feats_2d ``(M, C)`` their fine
            features.
        scores: ``(N,)`` s_p (differentiable); selected ``(N0,)`` indices of K_P (after the cap).
        pose: ``(4, 4)`` the pose head's cloud_to_camera, None when K_I or K_P is empty (or not
            run).
        learned: ``(N,)`` bool K_P before the cap (what L_key and the Table 5 metrics read).
    """

    pixels: Tensor
    feats_2d: Tensor
    scores: Tensor
    selected: Tensor
    pose: Tensor | None
    learned: Tensor | None = None
    gt_share: float = float("nan")  # share of the cloud in L_key's GT mask (set by sample_losses)


class MinCDMethod(MatrMethod):
    """MATR + MinCD-Net (module docstring)."""

    method_key = "mincd"

    def __init__(
        self,
        cfg: dict,
        neighbor_limits: list[int] | None = None,
        train_scenes: tuple[str, ...] = (),
    ):
        super().__init__(cfg, neighbor_limits, train_scenes)
        m = self.cfg.mincd
        if str(m.chamfer_reduction) not in CHAMFER_REDUCTIONS:
            raise InputError(
                "mincd.chamfer_reduction",
                f"expected one of {', '.join(CHAMFER_REDUCTIONS)}, got {m.chamfer_reduction!r}",
            )
        if str(m.test_pose) not in TEST_POSES:
            raise InputError(
                "mincd.test_pose", f"expected one of {', '.join(TEST_POSES)}, got {m.test_pose!r}"
            )
        for key in ("epochs_factor",):
            if not float(m[key]) > 0:
                raise InputError(f"mincd.{key}", f"expected > 0, got {m[key]}")
        if not 0 <= float(m.warmup_share) < 1:
            raise InputError("mincd.warmup_share", f"expected in [0, 1), got {m.warmup_share}")
        self.pose_head = PoseHead.from_config(self.cfg)
        self._detector: KeypointDetector | None = None
        self._detector_key: tuple | None = None
        self.detector()  # fail fast on a bad detector / missing SuperPoint weights
        self._state_cache: tuple[int, int, KeypointState] | None = None

    # ------------------------------------------------------------ schedule and weights
    def num_epochs(self) -> int:
        """``round(epochs_factor * train.epochs)`` (paper: 40 = 2 x 20)."""
        return max(1, int(round(float(self.cfg.mincd.epochs_factor) * int(self.cfg.train.epochs))))

    def warmup_epochs(self) -> int:
        """Epochs with lambda_1 = lambda_2 = 0 (paper: the first 20 of 40)."""
        return int(round(float(self.cfg.mincd.warmup_share) * self.num_epochs()))

    def own_losses_from(self) -> int:
        """L_key and L_Chamfer are on from the first epoch after the warm-up."""
        return self.warmup_epochs()

    def own_losses_name(self) -> str:
        return "L_key and L_Chamfer (after the warm-up)"

    def loss_weights(self, epoch: int | None = None) -> tuple[float, float]:
        """``(lambda_1, lambda_2)`` at ``epoch`` (0-based; default: the current one)."""
        m = self.cfg.mincd
        epoch = self.current_epoch if epoch is None else epoch
        if epoch < self.own_losses_from():
            return 0.0, 0.0
        lk, lc = float(m.lambda_key), float(m.lambda_chamfer)
        if bool(m.official_weights):
            lk = OFFICIAL_LAMBDA_KEY if lk != 0 else 0.0
            lc = OFFICIAL_LAMBDA_CHAMFER if lc != 0 else 0.0
        return lk, lc

    def score_thresholds(self) -> tuple[float, float]:
        """``(s_th for K_P and L_key, s_th for the Table 5 metrics)``."""
        if bool(self.cfg.mincd.official_score_thresholds):
            return OFFICIAL_KEYPOINT_THRESHOLD, OFFICIAL_METRIC_THRESHOLD
        s = float(self.cfg.mincd.score_threshold)
        return s, s

    def keypoint_share(self) -> float | None:
        """``mincd.keypoint_share``: K_P = this share of the cloud's best-scored points; None =
        ``s_th``."""
        share = self.cfg.mincd.get("keypoint_share")
        return None if share is None else float(share)

    def learned_keypoints(self, scores: Tensor, metric: bool = False) -> Tensor:
        """K_P as a bool mask ``(N,)``: the share rule when set, else ``s_th`` (``metric``: Table
        5's)."""
        share = self.keypoint_share()
        if share is not None:
            return select_keypoints(scores, share=share)
        return select_keypoints(scores, threshold=self.score_thresholds()[1 if metric else 0])

    def detector(self) -> KeypointDetector:
        m = self.cfg.mincd
        key = tuple(
            str(m[k])
            for k in (
                "detector",
                "num_keypoints",
                "quality_level",
                "min_distance_px",
                "fast_threshold",
                "superpoint_weights",
                "superpoint_threshold",
            )
        )
        if self._detector is None or key != self._detector_key:
            self._detector, self._detector_key = KeypointDetector.from_config(m), key
        return self._detector

    # ------------------------------------------------------------ keypoints
    def keypoint_pixels(self, batch: Batch, i: int) -> Tensor:
        """K_I of sample ``i``: ``(M, 2)`` integer-valued float (u, v) on the network image,
        unique."""
        return detect_keypoint_pixels(self.detector(), batch.image_u8[i])

    def keypoint_state(
        self, out: MatrOutput, batch: Batch, i: int, with_pose: bool = True
    ) -> KeypointState:
        """Scores, K_P and (if ``with_pose``) the pose head's T of sample ``i`` (module docstring,
        steps 1-4)."""
        if self._state_cache is not None and self._state_cache[:2] == (id(out), int(with_pose)):
            return self._state_cache[2]
        uv = self.keypoint_pixels(batch, i).to(out.img_feats_f.device)
        feats_2d = out.img_feats_f[:, uv[:, 1], uv[:, 0]].t()  # (M, C)
        pixels = uv.to(out.pcd_feats_f.dtype)
        scores, _ = keypoint_scores(feats_2d, out.pcd_feats_f)
        learned = (
            self.learned_keypoints(scores)
            if uv.shape[0]
            else torch.zeros_like(scores, dtype=torch.bool)
        )
        selected = torch.nonzero(learned).flatten()
        cap = self.cfg.mincd.max_keypoints_3d
        if cap and selected.numel() > int(cap):
            pick = (
                torch.linspace(0, selected.numel() - 1, int(cap), device=selected.device)
                .round()
                .long()
            )
            selected = selected[pick]
        pose = None
        if with_pose and uv.shape[0] > 0 and selected.numel() > 0:
            bearings = bearing_vectors(pixels, batch.intrinsics[i].to(pixels.dtype))
            _, pose = self.pose_head(
                bearings, feats_2d, batch.points[i][selected], out.pcd_feats_f[selected]
            )
        state = KeypointState(pixels, feats_2d, scores, selected, pose, learned)
        self._state_cache = (id(out), int(with_pose), state)
        return state

    # ------------------------------------------------------------ losses
    def sample_losses(
        self, out: MatrOutput, batch: Batch, i: int
    ) -> tuple[Tensor, Tensor, KeypointState]:
        """Unweighted ``(L_key, L_Chamfer, state)`` of sample ``i``."""
        m = self.cfg.mincd
        self._state_cache = None  # a fresh forward per training step
        st = self.keypoint_state(out, batch, i)
        zero = attached_zero(out.img_feats_f, out.pcd_feats_f)
        points, k, gt = batch.points[i], batch.intrinsics[i], batch.cloud_to_camera[i]
        dist2 = keypoint_pixel_distances(
            st.pixels, points, gt, k, batch.depth[i], float(m.visibility_tolerance)
        )
        if bool(m.official_key_loss):
            radii = [float(r) for r in m.official_key_disks_px]
            l_key = keypoint_mse_loss(st.scores, [dist2 <= r * r for r in radii]) + zero
        else:
            l_key = keypoint_iou_loss(st.scores, dist2 <= float(m.tau_px2), st.learned) + zero
        st.gt_share = mask_share(
            dist2 <= float(m.tau_px2)
        )  # Eq. 14's GT mask (the official loss reads disks)
        if st.pose is None:
            l_cd = zero
        else:
            official = bool(m.official_chamfer)
            l_cd = projected_chamfer_loss(
                st.pixels,
                points[st.selected],
                st.pose,
                k,
                squared=not official,
                reduction="mean" if official else str(m.chamfer_reduction),
                min_depth=float(m.min_depth),
            )
            l_cd = l_cd + zero
        return l_key, l_cd, st

    def extra_losses(self, outputs: list[MatrOutput], batch: Batch) -> ExtraLosses:
        """``key_loss = lambda_1 L_key``, ``chamfer_loss = lambda_2 L_Chamfer`` (means over the
        batch), and logged only: the unweighted terms, the numbers of 2D and 3D keypoints; per pair
        (the run record's ``training_stats``): |K_P| and its share of the cloud, the GT mask's
        share, both unweighted terms."""
        lk, lc = self.loss_weights()
        keys, cds, n2, n3 = [], [], [], []
        per_pair: dict[str, list[float]] = {name: [] for name in PER_PAIR}
        for i, out in enumerate(outputs):
            l_key, l_cd, st = self.sample_losses(out, batch, i)
            keys.append(l_key)
            cds.append(l_cd)
            n2.append(float(st.pixels.shape[0]))
            n3.append(float(st.selected.numel()))
            learned = (
                st.learned
                if st.learned is not None
                else torch.zeros_like(st.scores, dtype=torch.bool)
            )
            for name, value in zip(
                PER_PAIR,
                (
                    float(learned.sum()),
                    mask_share(learned),
                    st.gt_share,
                    float(l_key.detach()),
                    float(l_cd.detach()),
                ),
                strict=False,
            ):
                per_pair[name].append(value)
        self._state_cache = None
        l_key, l_cd = torch.stack(keys).mean(), torch.stack(cds).mean()
        device = l_key.device
        return ExtraLosses(
            added={"key_loss": lk * l_key, "chamfer_loss": lc * l_cd},
            logged={
                "key": l_key.detach(),
                "chamfer": l_cd.detach(),
                "keypoints_2d": torch.tensor(float(np.mean(n2)), device=device),
                "keypoints_3d": torch.tensor(float(np.mean(n3)), device=device),
            },
            per_pair=per_pair,
        )

    def training_summary(self, rows: list[dict]) -> dict[str, Any]:
        """MATR's summary (steps, per-epoch curves of every term, ``key`` and ``chamfer`` the
        unweighted L_key and L_Chamfer) plus, over the steps with the own losses on (epoch >= the
        warm-up's end): ``key_nonzero_share`` / ``chamfer_nonzero_share``, the share of those steps
        whose batch L_key / L_Chamfer is finite and not 0, and ``mincd_losses_nonzero_share``, the
        smaller of the two; the per-epoch curves of both shares (``curves.key_nonzero``,
        ``curves.chamfer_nonzero``); per pair over every step, the distributions of |K_P|
        (``keypoints_3d_per_pair``), of its share of the cloud and of the GT mask's share
        (``gt_mask_share_per_pair``); the K_P rule in use."""
        out = super().training_summary(rows)
        start = self.own_losses_from()
        on = [r for r in rows if int(r["epoch"]) >= start]

        def live(r: dict, key: str) -> bool:
            v = r.get(key)
            return v is not None and math.isfinite(v) and v != 0.0

        def share(subset: list[dict], key: str) -> float | None:
            return sum(live(r, key) for r in subset) / len(subset) if subset else None

        shares = {k: share(on, k) for k in ("key", "chamfer")}
        both = None if None in shares.values() else min(shares.values())
        epochs = out["curves"]["epoch"]
        for k in ("key", "chamfer"):
            out["curves"][f"{k}_nonzero"] = [
                share([r for r in rows if int(r["epoch"]) == e], k) for e in epochs
            ]

        def pair(name: str) -> list[float]:
            return [x for r in rows for x in r.get(f"pair/{name}", [])]

        rule = (
            {"keypoint_share": self.keypoint_share()}
            if self.keypoint_share() is not None
            else {"score_threshold": self.score_thresholds()[0]}
        )
        out.update(
            {
                "own_losses_steps": len(on),
                "key_nonzero_share": shares["key"],
                "chamfer_nonzero_share": shares["chamfer"],
                "mincd_losses_nonzero_share": both,
                "keypoints_3d_per_pair": distribution(pair("kp_count")),
                "keypoint_share_per_pair": distribution(pair("kp_share")),
                "gt_mask_share_per_pair": distribution(pair("gt_share")),
                "keypoint_rule": rule,
                "tau_px2": float(self.cfg.mincd.tau_px2),
            }
        )
        return out

    # ------------------------------------------------------------ evaluation
    def estimate_pose(self, out: MatrOutput, batch: Batch, i: int) -> np.ndarray | None:
        """None (RANSAC-PnP, paper) unless ``mincd.test_pose=head``: the pose head's T (NaN =
        failure when K_I or K_P is empty)."""
        if str(self.cfg.mincd.test_pose) != "head":
            return None
        st = self.keypoint_state(out, batch, i)
        if st.pose is None:
            return np.full((4, 4), np.nan)
        return st.pose.detach().cpu().double().numpy()

    def pair_metrics(self, out: MatrOutput, batch: Batch, i: int) -> dict[str, float]:
        """Table 5 of pair ``i``: key_precision, key_recall, key_count (metrics/keypoints.py)."""
        st = self.keypoint_state(out, batch, i, with_pose=str(self.cfg.mincd.test_pose) == "head")
        dist2 = keypoint_pixel_distances(
            st.pixels,
            batch.points[i],
            batch.cloud_to_camera[i],
            batch.intrinsics[i],
            batch.depth[i],
            float(self.cfg.mincd.visibility_tolerance),
        )
        learned = st.learned if self.keypoint_share() is not None else self.score_thresholds()[1]
        values = keypoint_quality(st.scores, dist2, learned, float(self.cfg.mincd.metric_radius_px))
        self._state_cache = None
        return values
