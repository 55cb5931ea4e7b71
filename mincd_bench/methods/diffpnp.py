"""+Diff. PnP: MATR trained with the pose loss of Eq. (4) (or EPro-PnP's KL loss) through a
differentiable weighted PnP.

Per training sample, the fine correspondences ``(corr_points, corr_pixels)`` that MATR's matcher
returns (similarity ``0.5 (cos + 1) > 0.75``, Eq. (5)'s indicator) are weighted by their scores
``corr_scores`` (the soft version of the indicator; the only path by which the pose depends on the
network), and ``T_hat`` comes from :func:`mincd_bench.geometry.epnp.solve_pnp` (weighted EPnP ->
LM on the weighted reprojection error of Eq. (5) -> implicit-function gradient). The loss

    L = L_MATR + alpha * ||T_hat - T||^2                                        (Eq. 4)

is added to MATR's circle losses. A sample with fewer than 4 correspondences, or whose solve did
not converge, adds exactly 0 (attached to the graph, never NaN): early in training the matcher
often returns no fine correspondence at all. Test time is the protocol's RANSAC-PnP, as for MATR.

Config ``diffpnp`` (``experiments/profiles/paper.yaml``; the paper gives no alpha):

- ``loss`` (``pnp``): ``pnp`` = Eq. (4) as above (the default our users asked for); ``epro`` =
  EPro-PnP's Monte-Carlo KL pose loss over the same solver (:mod:`mincd_bench.losses.epro`:
  ``c(T_gt) / 2 + log Z`` of the weighted reprojection cost, proposal centred on the solver's pose),
  ``epro_samples`` (512, EPro-PnP's count) draws, proposal ``epro_proposal_scale`` (1.0) x the
  Laplace width; the batch mean is weighted by ``alpha`` too.
- ``alpha`` (1.0): Eq. (4)'s weight.
- ``pose_form`` (``matrix``): the norm of Eq. (4), see :mod:`mincd_bench.losses.pose`.
- ``start_epoch`` (0): epochs before the pose loss is switched on.
- ``min_correspondences`` (4): fewer -> the sample adds 0.
- ``max_correspondences`` (null = all): keep the highest-scoring ones when set (a CPU budget).
- ``huber`` (null): Huber threshold (px) of the PnP cost; null = Eq. (5)'s plain least squares.
- ``max_iterations`` (50): LM iteration cap.
- ``max_error`` (null): clip each sample's squared pose error (null = no clip, paper).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mincd_bench.data.batch import Batch
from mincd_bench.errors import InputError
from mincd_bench.geometry.epnp import solve_pnp
from mincd_bench.losses.epro import epro_kl_loss
from mincd_bench.losses.pose import diffpnp_pose_loss
from mincd_bench.losses.zero import attached_zero
from mincd_bench.methods.base import ExtraLosses, MatrMethod
from mincd_bench.models.matr import MatrOutput

LOSSES = ("pnp", "epro")


class DiffPnPMethod(MatrMethod):
    """MATR + Eq. (4) through the weighted EPnP + LM layer (see the module docstring)."""

    method_key = "diffpnp"

    def __init__(
        self,
        cfg: dict,
        neighbor_limits: list[int] | None = None,
        train_scenes: tuple[str, ...] = (),
    ):
        super().__init__(cfg, neighbor_limits, train_scenes)
        if "diffpnp" not in self.cfg:
            raise InputError(
                "config", "no `diffpnp:` section (experiments/profiles/paper.yaml defines it)"
            )
        self.pnp_cfg = self.cfg.diffpnp
        if int(self.pnp_cfg["min_correspondences"]) < 4:
            raise InputError("diffpnp.min_correspondences", "PnP needs at least 4 correspondences")
        if str(self.pnp_cfg["loss"]) not in LOSSES:
            raise InputError(
                "diffpnp.loss", f"expected one of {', '.join(LOSSES)}, got {self.pnp_cfg['loss']!r}"
            )

    def correspondences(self, out: MatrOutput) -> tuple[Tensor, Tensor, Tensor]:
        """``(points, pixels, weights)`` of the fine matches the solver uses (the
        ``max_correspondences`` highest-scoring when set)."""
        points, pixels, weights = out.corr_points, out.corr_pixels, out.corr_scores
        limit = self.pnp_cfg["max_correspondences"]
        if limit is not None and weights.numel() > int(limit):
            keep = torch.topk(weights.detach(), int(limit)).indices
            points, pixels, weights = points[keep], pixels[keep], weights[keep]
        return points, pixels, weights

    def solve(self, out: MatrOutput, intrinsics: Tensor):
        """Weighted PnP on one sample's fine correspondences: ``(PnPResult, K used)``, or
        ``(None, K)`` when there are fewer than ``min_correspondences``."""
        c = self.pnp_cfg
        points, pixels, weights = self.correspondences(out)
        k = weights.numel()
        if k < int(c["min_correspondences"]):
            return None, k
        result = solve_pnp(
            points[None],
            pixels[None],
            intrinsics,
            weights[None],
            huber=c["huber"],
            max_iterations=int(c["max_iterations"]),
        )
        return result, k

    def epro_loss(
        self, outputs: list[MatrOutput], batch: Batch, poses: list[Tensor], valid: list[bool]
    ) -> Tensor:
        """``alpha x`` the batch mean of EPro-PnP's KL loss (:mod:`mincd_bench.losses.epro`) over
        the valid samples (invalid ones add 0); the proposal is centred on the solver's pose. The
        Monte-Carlo draws are seeded by ``(global_step, sample)``, so a rerun of a step draws the
        same poses."""
        c = self.pnp_cfg
        total = attached_zero(outputs[0].corr_scores)
        for i, (out, pose, ok) in enumerate(zip(outputs, poses, valid, strict=False)):
            if not ok:
                continue
            points, pixels, weights = self.correspondences(out)
            g = torch.Generator(device=weights.device).manual_seed(int(self.global_step) * 1009 + i)
            total = total + epro_kl_loss(
                points,
                pixels,
                batch.intrinsics[i],
                weights,
                pose,
                batch.cloud_to_camera[i],
                samples=int(c["epro_samples"]),
                generator=g,
                huber=c["huber"],
                proposal_scale=float(c["epro_proposal_scale"]),
            )
        return float(c["alpha"]) * total / len(outputs)

    def own_losses_from(self) -> int:
        """Eq. (4)'s pose loss is on from ``diffpnp.start_epoch``."""
        return int(self.pnp_cfg["start_epoch"])

    def own_losses_name(self) -> str:
        return "the pose loss of Eq. (4) (from diffpnp.start_epoch)"

    def extra_losses(self, outputs: list[MatrOutput], batch: Batch) -> ExtraLosses:
        """``pose_loss`` (Eq. 4, or EPro-PnP's KL); logged: the share of samples whose PnP converged
        and the mean number of correspondences it was given."""
        c = self.pnp_cfg
        # zero attached to the graph of every sample (a loss that is always backward-able)
        zero = sum(attached_zero(out.corr_scores) for out in outputs) + attached_zero(
            outputs[0].img_feats_f
        )
        if self.current_epoch < self.own_losses_from():
            return ExtraLosses(added={"pose_loss": zero})
        poses, valid, counts = [], [], []
        for i, out in enumerate(outputs):
            result, k = self.solve(out, batch.intrinsics[i])
            counts.append(float(k))
            if result is None or not bool(result.converged[0]):
                poses.append(torch.eye(4, dtype=zero.dtype, device=zero.device))
                valid.append(False)
            else:
                poses.append(result.cloud_to_camera[0])
                valid.append(True)
        valid_t = torch.tensor(valid, device=zero.device)
        loss = zero
        if valid_t.any() and str(c["loss"]) == "epro":
            loss = loss + self.epro_loss(outputs, batch, poses, valid)
        elif valid_t.any():
            loss = loss + diffpnp_pose_loss(
                torch.stack(poses),
                batch.cloud_to_camera.to(zero.dtype),
                valid_t,
                alpha=float(c["alpha"]),
                form=str(c["pose_form"]),
                max_error=c["max_error"],
            )
        return ExtraLosses(
            added={"pose_loss": loss},
            logged={
                "pnp_valid": valid_t.to(zero.dtype).mean(),
                "pnp_correspondences": torch.tensor(
                    counts, dtype=zero.dtype, device=zero.device
                ).mean(),
            },
        )
