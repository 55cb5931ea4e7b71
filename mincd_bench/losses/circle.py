"""2D3D-MATR's correspondence losses: a weighted circle loss on patch pairs and one on pixel-point
pairs.

Circle loss (Sun et al. 2020, in the distance form of vision3d) on a distance matrix ``d (N, M)``:
for each row (and each column) with at least one positive and one negative,

    L_row = softplus( LSE_pos[ g * (d - m_p) * a_p ] + LSE_neg[ g * (m_n - d) * a_n ] ) / g
    a_p = max(0, d - o_p) * s_p (detached),  a_n = max(0, o_n - d) * s_n (detached)

and the loss is ``(mean over rows + mean over columns) / 2``. ``m`` are the margins, ``o`` the
optima (equal to the margins in 2D3D-MATR), ``g`` the log scale, ``s`` optional pair weights.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mincd_bench.data.batch import Batch
from mincd_bench.errors import InputError
from mincd_bench.geometry.feature_distance import unit_feature_distances
from mincd_bench.geometry.pixel_point_pairs import is_gt_pair, pixel_point_distances
from mincd_bench.losses.zero import attached_zero

BIG = 1e5


def circle_loss(
    dists: Tensor,
    pos_masks: Tensor,
    neg_masks: Tensor,
    pos_margin: float,
    neg_margin: float,
    pos_optimal: float,
    neg_optimal: float,
    log_scale: float,
    pos_scales: Tensor | None = None,
    neg_scales: Tensor | None = None,
) -> Tensor:
    """Circle loss (see module docstring) of ``dists (N, M)`` with bool ``pos_masks``/``neg_masks``.

    Returns a scalar; exactly 0 (still attached to ``dists``) when no row or column has both a
    positive and a negative (the official code would return NaN there).
    """
    pos_w = (dists - BIG * (~pos_masks).to(dists.dtype) - pos_optimal).clamp(min=0)
    neg_w = (neg_optimal - dists - BIG * (~neg_masks).to(dists.dtype)).clamp(min=0)
    if pos_scales is not None:
        pos_w = pos_w * pos_scales
    if neg_scales is not None:
        neg_w = neg_w * neg_scales
    pos_logits = log_scale * (dists - pos_margin) * pos_w.detach()
    neg_logits = log_scale * (neg_margin - dists) * neg_w.detach()
    terms = []
    for dim in (-1, -2):
        anchors = (pos_masks.any(dim) & neg_masks.any(dim)).detach()
        if anchors.any():
            per = (
                F.softplus(torch.logsumexp(pos_logits, dim) + torch.logsumexp(neg_logits, dim))
                / log_scale
            )
            terms.append(per[anchors].mean())
        else:
            terms.append(attached_zero(dists))
    return (terms[0] + terms[1]) / 2


def _section(cfg, name):
    sec = cfg.loss[name]
    return dict(
        pos_margin=sec.positive_margin,
        neg_margin=sec.negative_margin,
        pos_optimal=sec.positive_optimal,
        neg_optimal=sec.negative_optimal,
        log_scale=sec.log_scale,
    )


class CoarseCircleLoss(nn.Module):
    """Overlap-weighted circle loss on image-patch x point-patch feature distances.

    Positives: min(img overlap, pcd overlap) > ``positive_overlap`` (0.3), weighted by
    sqrt(min overlap). Negatives: max overlap < ``negative_overlap`` (0.2), i.e. both sides
    below it (the paper's definition); ``loss.official_negative_mask: true`` uses the min overlap
    instead, as the official ``loss.py`` does (it reads the min array into ``max_overlaps``), so a
    pair that overlaps well on one side only also counts as negative.
    Distances: ``sqrt(2 - 2 cos + 1e-8)`` of the unit coarse features.
    """

    def __init__(self, cfg):
        super().__init__()
        self.kw = _section(cfg, "coarse")
        self.pos_overlap = cfg.loss.coarse.positive_overlap
        self.neg_overlap = cfg.loss.coarse.negative_overlap
        self.official_negative_mask = bool(cfg.loss.official_negative_mask)

    def forward(self, img_feats: Tensor, pcd_feats: Tensor, overlaps) -> Tensor:
        """``img_feats (P, C)``, ``pcd_feats (M, C)`` unit; ``overlaps``: a PatchOverlaps with
        global indices."""
        dists = unit_feature_distances(img_feats, pcd_feats)
        p, m = dists.shape
        min_ov = overlaps.dense(p, m, "min").to(dists.dtype)
        neg_ov = (
            min_ov if self.official_negative_mask else overlaps.dense(p, m, "max").to(dists.dtype)
        )
        pos = min_ov > self.pos_overlap
        neg = neg_ov < self.neg_overlap
        return circle_loss(dists, pos, neg, pos_scales=torch.sqrt(min_ov * pos), **self.kw)


class FineCircleLoss(nn.Module):
    """Circle loss on up to ``max_correspondences`` sampled GT pixel-point pairs.

    The sampled pixels and points form an ``S x S`` problem: (i, j) is positive if it passes the GT
    pair rule (:mod:`mincd_bench.geometry.pixel_point_pairs`: the 3D distance between pixel i's
    back-projection and point j (camera frame) < ``positive_radius_3d`` AND the 2D distance between
    pixel i and point j's projection < ``positive_radius_2d``); negative if the 3D distance >
    ``negative_radius_3d`` OR the 2D distance > ``negative_radius_2d``.
    Feature distances are squared L2 of the unit fine features (``2 - 2 cos``), as the official
    code (vision3d ``pairwise_distance`` default); ``loss.fine.squared_distance: false`` uses L2.
    """

    def __init__(self, cfg):
        super().__init__()
        f = cfg.loss.fine
        self.kw = _section(cfg, "fine")
        self.max_corr = int(f.max_correspondences)
        self.pos3, self.pos2 = f.positive_radius_3d, f.positive_radius_2d
        self.neg3, self.neg2 = f.negative_radius_3d, f.negative_radius_2d
        self.squared = bool(f.squared_distance)

    def forward(
        self,
        img_feats_f: Tensor,
        pcd_feats_f: Tensor,
        corr_pixels: Tensor,
        corr_indices: Tensor,
        depth: Tensor,
        intrinsics: Tensor,
        points: Tensor,
        cloud_to_camera: Tensor,
    ) -> Tensor:
        """``img_feats_f (C, H, W)`` / ``pcd_feats_f (N, C)`` unit; GT ``corr_pixels (G, 2)`` (u, v)
        and ``corr_indices (G,)``; ``depth (H, W)`` m; ``intrinsics (3, 3)``; ``points (N, 3)``
        cloud frame; ``cloud_to_camera (4, 4)``."""
        g = corr_indices.numel()
        if g == 0:
            return attached_zero(img_feats_f, pcd_feats_f)
        if g > self.max_corr:
            sel = torch.randperm(g, device=corr_indices.device)[: self.max_corr]
            corr_pixels, corr_indices = corr_pixels[sel], corr_indices[sel]
        u, v = corr_pixels[:, 0].long(), corr_pixels[:, 1].long()
        dist = pixel_point_distances(
            corr_pixels, depth, points[corr_indices], cloud_to_camera, intrinsics
        )
        pos = is_gt_pair(
            dist.dist_3d, dist.dist_2d, self.pos3, self.pos2
        )  # GT pairs: both depths positive
        neg = (dist.dist_3d > self.neg3) | (dist.dist_2d > self.neg2)
        fi = img_feats_f[:, v, u].t()  # (S, C)
        fp = pcd_feats_f[corr_indices]
        dists = unit_feature_distances(fi, fp, squared=self.squared)
        return circle_loss(dists, pos, neg, **self.kw)


class MatrLoss(nn.Module):
    """2D3D-MATR's training loss: ``loss = w_c * coarse + w_f * fine`` (weights 1, official).

    ``forward(outputs (MatrOutput or list of them, one per sample), batch) -> {"loss",
    "coarse_loss", "fine_loss"}``, each the mean over the batch's samples. Needs the GT patch
    overlaps in the outputs (``Matr.forward`` computes them).
    """

    def __init__(self, cfg):
        super().__init__()
        self.coarse = CoarseCircleLoss(cfg)
        self.fine = FineCircleLoss(cfg)
        self.w_c = float(cfg.loss.coarse.weight)
        self.w_f = float(cfg.loss.fine.weight)

    def forward(self, outputs, batch: Batch) -> dict[str, Tensor]:
        outputs = outputs if isinstance(outputs, (list, tuple)) else [outputs]
        if len(outputs) != batch.size:
            raise InputError(
                "MatrLoss", f"expected one output per sample ({batch.size}), got {len(outputs)}"
            )
        coarse, fine = [], []
        for i, out in enumerate(outputs):
            if out.gt_overlaps is None:
                raise InputError(
                    "MatrLoss", "the output has no GT patch overlaps (use Matr.forward)"
                )
            coarse.append(self.coarse(out.img_feats_c, out.pcd_feats_c, out.gt_overlaps))
            fine.append(
                self.fine(
                    out.img_feats_f,
                    out.pcd_feats_f,
                    batch.corr_pixels[i],
                    batch.corr_indices[i],
                    batch.depth[i],
                    batch.intrinsics[i],
                    batch.points[i],
                    batch.cloud_to_camera[i],
                )
            )
        c = torch.stack(coarse).mean() * self.w_c
        f = torch.stack(fine).mean() * self.w_f
        return {"loss": c + f, "coarse_loss": c, "fine_loss": f}
