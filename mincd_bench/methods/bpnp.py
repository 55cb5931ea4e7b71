"""+BPnPNet: MATR trained with BPnPNet's blind-PnP losses (Campbell et al., ECCV 2020).

How BPnPNet is attached to MATR (the paper says only that it supervises the backbone through its
declarative PnP layer; this is our reading, each choice a switch in ``bpnp``):

1. **Keypoints** (``keypoints``): ``matches`` (default) = the distinct pixels (``m``) and distinct
   points (``n``) of MATR's fine correspondences, i.e. MATR's matcher acts as the 2D and 3D keypoint
   detector and BPnPNet re-assigns them blindly; ``patches`` = pixels and points sampled uniformly
   from the matched patch pairs' members (available even when no fine match passes the threshold).
   Each side is capped at ``max_keypoints`` (``matches``: highest best-match score first);
   :mod:`mincd_bench.models.bpnp_keypoints`.
2. **Features**: the unit fine features of MATR at those pixels / points (``feature_head: none``),
   or BPnPNet's context-normalised residual network on ``[feature, coordinates]`` (``cne``,
   :mod:`mincd_bench.models.context_norm`).
3. **Assignment**: ``P = Sinkhorn(-M / mu)`` on the pairwise L2 feature distances ``M (m, n)`` with
   uniform marginals ``1/m``, ``1/n`` (``P`` sums to 1), ``mu = temperature`` (official 0.1),
   ``sinkhorn_iterations`` unrolled log-domain iterations (the official code stops on a 1e-9
   tolerance and differentiates Sinkhorn declaratively; the result is the same plan), the gradient
   that of the unrolled iterations (``sinkhorn_backward``: ``fused`` replays them in reverse from
   the stored potentials, O(m n + iterations (m + n)) memory; ``checkpoint`` / ``autograd`` the same
   gradient by torch.utils.checkpoint / plain autograd, :mod:`mincd_bench.geometry.sinkhorn`).
4. **Pose**: the declarative RANSAC-PnP layer (:mod:`mincd_bench.geometry.declarative_pnp`):
   seeded RANSAC-P3P on the top-k entries of ``P`` for the start (``ransac_*``), LM on the
   P-weighted angular cost ``sum_ij P_ij (1 - b_i^T N(R p_j + t))`` (``max_iterations``), implicit
   gradient to ``P`` (DDN Lemma 4.3, columns clipped at ``max_jacobian_norm``). Gradients reach
   MATR through ``P`` only (pixels and points are constants, as in BPnPNet). With a diffuse ``P``
   (untrained features, or keypoints without a partner: the uniform marginals force their mass
   onto wrong pairs, there is no dustbin in BPnPNet) the optimum drifts, typically to a camera
   far away; the clipped pose terms then carry no gradient, which is why they start late.
5. **Loss** (official ``TotalLoss``): ``L = L_MATR + w_c sum_ij (1 - 2 C_ij) P_ij +
   gamma (min(angle, pi/2) + min(||dt||, 1 m))``; ``C`` = the GT pairs among the keypoints (3D
   distance between the pixel's back-projection and the GT-transformed point below
   ``data.matching_radius_3d`` and 2D distance below ``data.matching_radius_2d``: the DataModule's
   GT rule, :mod:`mincd_bench.geometry.pixel_point_pairs`). The pose terms start after the first
   ``warmup_share`` of the epochs (official: pose loss from a chosen epoch on; the paper gives no
   value).

A sample with fewer than ``min_keypoints`` on a side adds an attached 0; one without a RANSAC start
or whose LM did not converge adds 0 to the pose terms. Logged: ``bpnp_keypoints`` (mean of
min(m, n)), ``bpnp_valid`` (share of samples with a converged pose), ``bpnp_rotation`` /
``bpnp_translation`` (clipped errors, batch means, invalid samples counted as 0). Test time is the
protocol's RANSAC-PnP.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from mincd_bench.data.batch import Batch
from mincd_bench.errors import InputError
from mincd_bench.geometry.declarative_pnp import declarative_pnp
from mincd_bench.geometry.feature_distance import unit_feature_distances
from mincd_bench.geometry.pixel_point_pairs import pixel_point_distances
from mincd_bench.geometry.sinkhorn import BACKWARDS, log_sinkhorn
from mincd_bench.losses.pose import bpnp_losses
from mincd_bench.losses.zero import attached_zero
from mincd_bench.methods.base import ExtraLosses, MatrMethod
from mincd_bench.models.bpnp_keypoints import KEYPOINT_SOURCES, Keypoints, select_keypoints
from mincd_bench.models.context_norm import ContextNormNet
from mincd_bench.models.matr import MatrOutput

FEATURE_HEADS = ("none", "cne")


class BPnPMethod(MatrMethod):
    """MATR + BPnPNet's correspondence and pose losses (see the module docstring)."""

    method_key = "bpnp"

    def __init__(
        self,
        cfg: dict,
        neighbor_limits: list[int] | None = None,
        train_scenes: tuple[str, ...] = (),
    ):
        super().__init__(cfg, neighbor_limits, train_scenes)
        if "bpnp" not in self.cfg:
            raise InputError(
                "config", "no `bpnp:` section (experiments/profiles/paper.yaml defines it)"
            )
        c = self.bp = self.cfg.bpnp
        if c.keypoints not in KEYPOINT_SOURCES:
            raise InputError(
                "bpnp.keypoints",
                f"expected one of {', '.join(KEYPOINT_SOURCES)}, got {c.keypoints!r}",
            )
        if c.feature_head not in FEATURE_HEADS:
            raise InputError(
                "bpnp.feature_head",
                f"expected one of {', '.join(FEATURE_HEADS)}, got {c.feature_head!r}",
            )
        if str(c.sinkhorn_backward) not in BACKWARDS:
            raise InputError(
                "bpnp.sinkhorn_backward",
                f"expected one of {', '.join(BACKWARDS)}, got {c.sinkhorn_backward!r}",
            )
        if int(c.min_keypoints) < 4:
            raise InputError(
                "bpnp.min_keypoints",
                f"PnP needs at least 4 pixels and 4 points, got {c.min_keypoints}",
            )
        if not 0.0 <= float(c.warmup_share) <= 1.0:
            raise InputError(
                "bpnp.warmup_share", f"expected a share in [0, 1], got {c.warmup_share}"
            )
        self.head_2d = self.head_3d = None
        if c.feature_head == "cne":
            channels = int(self.cfg.model.image.fine_channels)
            width, depth = int(c.head_width), int(c.head_depth)
            self.head_2d = ContextNormNet(
                channels + 2, width, depth
            )  # + normalised image coordinates
            self.head_3d = ContextNormNet(channels + 3, width, depth)  # + cloud coordinates

    # ------------------------------------------------------------ pieces
    def own_losses_from(self) -> int:
        """The pose terms are on from epoch ``floor(warmup_share * epochs)`` (0-based)."""
        return int(float(self.bp.warmup_share) * self.num_epochs())

    def own_losses_name(self) -> str:
        return "the pose terms (after bpnp.warmup_share of the epochs)"

    def pose_loss_active(self) -> bool:
        """True from epoch :meth:`own_losses_from` on."""
        return self.current_epoch >= self.own_losses_from()

    def keypoint_features(self, kp: Keypoints, intrinsics: Tensor) -> tuple[Tensor, Tensor]:
        """Unit features ``(m, D)``, ``(n, D)`` the assignment is computed on."""
        if self.head_2d is None:
            return kp.img_feats, kp.pcd_feats
        k = intrinsics.to(kp.pixels.dtype)
        xn = (kp.pixels - k[:2, 2]) / torch.stack([k[0, 0], k[1, 1]])
        f2 = self.head_2d(torch.cat([kp.img_feats, xn], 1).t()[None])[0].t()
        f3 = self.head_3d(torch.cat([kp.pcd_feats, kp.points], 1).t()[None])[0].t()
        return F.normalize(f2, dim=1), F.normalize(f3, dim=1)

    def assignment(self, img_feats: Tensor, pcd_feats: Tensor) -> Tensor:
        """Joint probabilities ``P (m, n)`` (sum 1) by Sinkhorn on the feature distances."""
        dists = unit_feature_distances(
            img_feats, pcd_feats, eps=0.0, floor=1e-12
        )  # sqrt(max(2 - 2 cos, 1e-12))
        log_p = log_sinkhorn(
            -dists[None],
            iterations=int(self.bp.sinkhorn_iterations),
            temperature=float(self.bp.temperature),
            backward=str(self.bp.sinkhorn_backward),
        )
        return log_p[0].exp()

    def keypoints(self, out: MatrOutput, batch: Batch, i: int) -> Keypoints:
        limit = self.bp.max_keypoints
        return select_keypoints(
            out, batch.points[i], str(self.bp.keypoints), None if limit is None else int(limit)
        )

    def solve_pose(
        self, probabilities: Tensor, kp: Keypoints, intrinsics: Tensor
    ) -> tuple[Tensor, bool]:
        """The declarative RANSAC-PnP layer on one sample: ``(cloud_to_camera (4, 4), converged)``;
        the pose is differentiable w.r.t. ``probabilities`` where converged."""
        c = self.bp
        topk = c.ransac_topk
        result = declarative_pnp(
            probabilities[None],
            kp.pixels[None],
            kp.points[None],
            intrinsics,
            topk=None if topk is None else int(topk),
            ransac_threshold=float(c.ransac_threshold),
            ransac_iterations=int(c.ransac_iterations),
            seed=int(c.ransac_seed),
            max_iterations=int(c.max_iterations),
            max_jacobian_norm=None if c.max_jacobian_norm is None else float(c.max_jacobian_norm),
        )
        return result.cloud_to_camera[0], bool(result.converged[0])

    # ------------------------------------------------------------ loss
    def extra_losses(self, outputs: list[MatrOutput], batch: Batch) -> ExtraLosses:
        c = self.bp
        zero = sum(attached_zero(out.img_feats_f, out.pcd_feats_f) for out in outputs)
        pose_on = self.pose_loss_active()
        corr_terms, rot_terms, trans_terms, valid, sizes = [], [], [], [], []
        for i, out in enumerate(outputs):
            kp = self.keypoints(out, batch, i)
            m, n = kp.sizes
            sizes.append((m, n))
            if min(m, n) < int(c.min_keypoints):
                valid.append(False)
                continue
            f2, f3 = self.keypoint_features(kp, batch.intrinsics[i])
            prob = self.assignment(f2, f3)
            gt_c = pixel_point_distances(
                kp.pixels, batch.depth[i], kp.points, batch.cloud_to_camera[i], batch.intrinsics[i]
            ).gt_pairs(
                float(self.cfg.data.matching_radius_3d), float(self.cfg.data.matching_radius_2d)
            )
            pose, ok = None, False
            if pose_on:
                pose, ok = self.solve_pose(prob, kp, batch.intrinsics[i])
            terms = bpnp_losses(
                prob[None],
                gt_c[None],
                None if pose is None else pose[None],
                batch.cloud_to_camera[i : i + 1].to(prob.dtype),
                None if pose is None else torch.tensor([ok], device=prob.device),
                gamma=float(c.gamma),
                max_rotation=float(c.max_rotation),
                max_translation=float(c.max_translation),
            )
            corr_terms.append(terms["correspondence"])
            if pose is not None:
                rot_terms.append(terms["rotation"])
                trans_terms.append(terms["translation"])
            valid.append(bool(ok))
        b = len(outputs)
        corr = zero + (torch.stack(corr_terms).sum() / b if corr_terms else 0)
        losses = ExtraLosses(added={"bpnp_corr_loss": float(c.correspondence_weight) * corr})
        if pose_on:
            rot = zero + (torch.stack(rot_terms).sum() / b if rot_terms else 0)
            trans = zero + (torch.stack(trans_terms).sum() / b if trans_terms else 0)
            losses.added["bpnp_pose_loss"] = float(c.gamma) * (rot + trans)
            losses.logged["bpnp_rotation"] = rot.detach()
            losses.logged["bpnp_translation"] = trans.detach()
            losses.logged["bpnp_valid"] = torch.tensor(
                sum(valid) / b, dtype=zero.dtype, device=zero.device
            )
        losses.logged["bpnp_keypoints"] = torch.tensor(
            sum(min(s) for s in sizes) / b, dtype=zero.dtype, device=zero.device
        )
        return losses
