"""2D3D-MATR assembled: backbones -> coarse transformer -> patch matching -> fine matching.

Per sample (clouds have different sizes; the image backbone runs on the whole batch):

1. image: ResNet-FPN -> 1/8 map (coarse) + full-resolution map (fine); points: KPConv-FPN ->
   stage-4 node features (coarse) + level-0 features (fine).
2. the 1/8 map resized (bilinear, align_corners) to ``image_tokens``; transformer with the nodes;
   the image tokens go through the patch feature pyramid -> one feature per image patch at
   every scale (``patch_scales``); unit-normalised coarse features.
3. point patches: every level-0 point joins its nearest node (<= ``max_patch_points`` nearest per
   node); a node is a valid patch with > ``min_patch_points`` points. Image patches are valid if
   one of their strided pixels has depth (``mask_image_patches_by_depth``, official).
4. mutual top-k patch matching; inside each matched pair, mutual top-k pixel-point matching on
   0.5 (cos + 1) of the unit fine features; duplicates removed.
5. the GT patch overlaps (for the coarse loss and PIR).

Config: ``model.image``, ``model.point``, ``model.transformer``, ``model.matching``,
``data.matching_radius_3d/2d`` (radii of the GT patch overlaps), ``data.image_size``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mincd_bench.data.batch import Batch
from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import apply_transform, project
from mincd_bench.models.image_backbone import ImageBackbone, PatchFeaturePyramid
from mincd_bench.models.image_patches import (
    ImagePatchGrid,
    PatchOverlaps,
    check_patch_config,
    flat_to_pixels,
    patch_overlaps,
)
from mincd_bench.models.matching import coarse_matching, fine_matching
from mincd_bench.models.patches import point_to_node_partition
from mincd_bench.models.point_backbone import PointBackbone
from mincd_bench.models.transformer import CoarseTransformer, token_pixels


@dataclass
class MatrOutput:
    """The model's output for ONE sample. ``P`` image patches, ``M`` nodes, ``N`` points, ``Q``
    patch pairs, ``K`` matches.

    Attributes:
        img_feats_c: ``(P, D)`` unit coarse features of all image patches (level by level,
            row-major).
        img_patch_masks: ``(P,)`` patches allowed to match.
        patch_grid: the image patch partition (levels, per-level strided pixel indices).
        pcd_feats_c: ``(M, D)`` unit coarse node features; pcd_points_c ``(M, 3)`` nodes (cloud
            frame).
        pcd_patch_indices: ``(M, Kc)`` member point indices of each node, padded with ``N``;
            pcd_patch_point_masks ``(M, Kc)`` real members; pcd_patch_masks ``(M,)`` valid patches.
        img_feats_f: ``(C, H, W)`` unit fine image features; pcd_feats_f ``(N, C)`` unit fine point
            features.
        patch_corr_img, patch_corr_pcd: ``(Q,)`` matched patch pairs (global image patch, node);
            patch_corr_distances ``(Q,)`` their coarse feature distance (lower is better).
        corr_pixels: ``(K, 2)`` float (u, v) px; corr_points ``(K, 3)`` cloud frame (m);
            corr_pixel_indices ``(K,)`` flat ``v * W + u``; corr_point_indices ``(K,)``;
            corr_scores ``(K,)`` 0.5 (cos + 1) of the fine features, differentiable.
        gt_overlaps: the GT patch pairs (global indices); None only in an output built by hand.
    """

    img_feats_c: Tensor
    img_patch_masks: Tensor
    patch_grid: ImagePatchGrid
    pcd_feats_c: Tensor
    pcd_points_c: Tensor
    pcd_patch_indices: Tensor
    pcd_patch_point_masks: Tensor
    pcd_patch_masks: Tensor
    img_feats_f: Tensor
    pcd_feats_f: Tensor
    patch_corr_img: Tensor
    patch_corr_pcd: Tensor
    patch_corr_distances: Tensor
    corr_pixels: Tensor
    corr_points: Tensor
    corr_pixel_indices: Tensor
    corr_point_indices: Tensor
    corr_scores: Tensor
    gt_overlaps: PatchOverlaps | None = None


class Matr(nn.Module):
    """2D3D-MATR. ``Matr(cfg)`` with the full config; see the module docstring.

    ``forward(batch) -> list[MatrOutput]`` (one per sample, GT patch overlaps included).
    The batch's ``extras["pyramid"]`` must hold each cloud's PointPyramid.
    """

    def __init__(self, cfg):
        super().__init__()
        m = cfg.model
        if m.image.fine_channels != m.point.fine_channels:
            raise InputError(
                "model.image.fine_channels / model.point.fine_channels",
                f"fine matching needs equal widths, got {m.image.fine_channels} and "
                f"{m.point.fine_channels}",
            )
        mt = m.matching
        self.stride = int(mt.patch_pixel_stride)
        self.scales = check_patch_config(
            cfg.data.image_size, m.transformer.image_tokens, mt.patch_scales, self.stride
        )
        self.tokens = tuple(int(x) for x in m.transformer.image_tokens)
        self.image_size = tuple(int(x) for x in cfg.data.image_size)
        self.max_patch_points = int(mt.max_patch_points)
        self.min_patch_points = int(mt.min_patch_points)
        self.depth_mask = bool(mt.mask_image_patches_by_depth)
        self.coarse_k, self.coarse_thr, self.coarse_min = (
            int(mt.coarse_topk),
            mt.coarse_threshold,
            int(mt.coarse_min_pairs),
        )
        self.fine_k, self.fine_thr = int(mt.fine_topk), float(mt.fine_threshold)
        self.fine_centering = bool(m.fine_centering)
        self.radius_3d = float(cfg.data.matching_radius_3d)
        self.radius_2d = float(cfg.data.matching_radius_2d)

        self.image_backbone = ImageBackbone.from_config(m.image)
        self.point_backbone = PointBackbone(m.point)
        self.transformer = CoarseTransformer.from_config(cfg)
        self.patch_pyramid = PatchFeaturePyramid(int(m.transformer.output_dim), len(self.scales))
        self._grids: dict = {}

    # ---------------------------------------------------------------- helpers
    def grid(self, height: int, width: int, device) -> ImagePatchGrid:
        key = (height, width, str(device))
        if key not in self._grids:
            if (height, width) != self.image_size:
                check_patch_config((height, width), self.tokens, self.scales, self.stride)
            self._grids[key] = ImagePatchGrid.build(height, width, self.scales, self.stride, device)
        return self._grids[key]

    def _coarse_image_feats(
        self, coarse_map: Tensor, pcd_feats: Tensor, nodes: Tensor
    ) -> tuple[Tensor, Tensor]:
        h, w = self.tokens
        tokens = F.interpolate(coarse_map, size=(h, w), mode="bilinear", align_corners=True)
        tokens = tokens.flatten(2).transpose(1, 2)  # (1, h*w, C)
        pixels = token_pixels(h, w, tokens.dtype, tokens.device)[None]
        img, pcd = self.transformer(tokens, pixels, pcd_feats[None], nodes[None])
        maps = self.patch_pyramid(img.transpose(1, 2).reshape(1, -1, h, w))
        img = torch.cat([x[0].flatten(1).t() for x in maps], dim=0)  # (P, D)
        return F.normalize(img, dim=1), F.normalize(pcd[0], dim=1)

    def _gt_overlaps(
        self,
        grid: ImagePatchGrid,
        img_patch_masks: Tensor,
        depth: Tensor,
        intrinsics: Tensor,
        points: Tensor,
        cloud_to_camera: Tensor,
        knn: Tensor,
        knn_masks: Tensor,
        node_masks: Tensor,
    ) -> PatchOverlaps:
        cam = apply_transform(points, cloud_to_camera.to(points.dtype))
        pix, _ = project(cam, intrinsics.to(points.dtype))
        return patch_overlaps(
            grid,
            depth,
            intrinsics,
            img_patch_masks,
            cam,
            pix,
            knn,
            knn_masks,
            node_masks,
            self.radius_3d,
            self.radius_2d,
        )

    # ---------------------------------------------------------------- forward
    def _sample(self, batch: Batch, i: int, coarse_map: Tensor, fine_map: Tensor) -> MatrOutput:
        if "pyramid" not in batch.extras:
            raise InputError(
                "batch.extras['pyramid']",
                "missing: the DataModule must run PyramidTransform in collate",
            )
        device = fine_map.device
        pyramid = batch.extras["pyramid"][i]
        if pyramid.points[0].device != device:
            pyramid = pyramid.to(device)
        points = batch.points[i]
        if pyramid.points[0].shape[0] != points.shape[0]:
            raise InputError(
                "batch.extras['pyramid']",
                f"level 0 has {pyramid.points[0].shape[0]} points, the cloud {points.shape[0]}",
            )
        pcd_c, pcd_f = self.point_backbone(batch.feats[i], pyramid)
        nodes = pyramid.points[-1]
        img_feats_c, pcd_feats_c = self._coarse_image_feats(coarse_map, pcd_c, nodes)
        if self.fine_centering:  # switch: each modality's mean feature removed before normalising
            fine_map = fine_map - fine_map.mean(dim=(1, 2), keepdim=True)
            pcd_f = pcd_f - pcd_f.mean(dim=0, keepdim=True)
        img_feats_f = F.normalize(fine_map, dim=0)  # (C, H, W)
        pcd_feats_f = F.normalize(pcd_f, dim=1)

        c, height, width = img_feats_f.shape
        grid = self.grid(height, width, device)
        depth = batch.depth[i]
        if self.depth_mask:
            valid = depth.reshape(-1) > 0
            img_patch_masks = torch.cat([valid[idx].any(1) for idx in grid.pixel_indices])
        else:
            img_patch_masks = torch.ones(grid.num_patches, dtype=torch.bool, device=device)
        with torch.no_grad():
            knn, knn_masks, _ = point_to_node_partition(points, nodes, self.max_patch_points)
        node_masks = knn_masks.sum(1) > self.min_patch_points

        pi, pp, pd = coarse_matching(
            img_feats_c.detach(),
            pcd_feats_c.detach(),
            img_patch_masks,
            node_masks,
            self.coarse_k,
            self.coarse_thr,
            self.coarse_min,
        )
        flat_f = img_feats_f.flatten(1).t()  # (H*W, C)
        pix_parts, pt_parts = [], []
        for level, pos, local in grid.split(pi):
            a, b = fine_matching(
                flat_f.detach(),
                pcd_feats_f.detach(),
                grid.pixel_indices[level][local],
                knn[pp[pos]],
                knn_masks[pp[pos]],
                self.fine_k,
                self.fine_thr,
            )
            pix_parts.append(a)
            pt_parts.append(b)
        n = points.shape[0]
        if pix_parts:
            key = torch.unique(torch.cat(pix_parts) * n + torch.cat(pt_parts))
            pix_idx, pt_idx = torch.div(key, n, rounding_mode="floor"), key % n
        else:
            pix_idx = pt_idx = torch.zeros(0, dtype=torch.long, device=device)
        scores = 0.5 * ((flat_f[pix_idx] * pcd_feats_f[pt_idx]).sum(-1) + 1.0)

        gt = self._gt_overlaps(
            grid,
            img_patch_masks,
            depth,
            batch.intrinsics[i],
            points,
            batch.cloud_to_camera[i],
            knn,
            knn_masks,
            node_masks,
        )
        return MatrOutput(
            img_feats_c=img_feats_c,
            img_patch_masks=img_patch_masks,
            patch_grid=grid,
            pcd_feats_c=pcd_feats_c,
            pcd_points_c=nodes,
            pcd_patch_indices=knn,
            pcd_patch_point_masks=knn_masks,
            pcd_patch_masks=node_masks,
            img_feats_f=img_feats_f,
            pcd_feats_f=pcd_feats_f,
            patch_corr_img=pi,
            patch_corr_pcd=pp,
            patch_corr_distances=pd,
            corr_pixels=flat_to_pixels(pix_idx, width).to(points.dtype),
            corr_points=points[pt_idx],
            corr_pixel_indices=pix_idx,
            corr_point_indices=pt_idx,
            corr_scores=scores,
            gt_overlaps=gt,
        )

    def forward(self, batch: Batch) -> list[MatrOutput]:
        image = batch.image
        if image.dim() != 4:
            raise InputError("batch.image", f"expected (B, 1, H, W), got {tuple(image.shape)}")
        coarse, fine = self.image_backbone(image)
        return [self._sample(batch, i, coarse[i : i + 1], fine[i]) for i in range(batch.size)]
