"""+BPnPNet's keypoints: the pixels and points of one sample that its blind-PnP layer assigns, from
MATR's output.

``source`` (config ``bpnp.keypoints``):

- ``matches`` (default): the distinct pixels (``m``) and distinct points (``n``) of MATR's fine
  correspondences, i.e. MATR's matcher acts as the 2D and 3D keypoint detector and BPnPNet
  re-assigns them blindly; capped at ``max_keypoints`` per side, highest best-match score first.
- ``patches``: pixels and points sampled uniformly from the matched patch pairs' members (available
  even when no fine match passes the threshold), at most ``max_keypoints`` per side.

Each keypoint carries MATR's unit fine feature at it (differentiable).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from mincd_bench.errors import InputError
from mincd_bench.models.matr import MatrOutput

KEYPOINT_SOURCES = ("matches", "patches")


@dataclass
class Keypoints:
    """One sample's blind-PnP input: ``m`` pixels and ``n`` points (no correspondence between them).

    Attributes:
        pixel_indices: ``(m,)`` flat ``v * W + u``; pixels ``(m, 2)`` float (u, v).
        point_indices: ``(n,)`` into the cloud; points ``(n, 3)`` cloud frame (m).
        img_feats: ``(m, C)``, pcd_feats ``(n, C)`` unit features (differentiable).
    """

    pixel_indices: Tensor
    pixels: Tensor
    point_indices: Tensor
    points: Tensor
    img_feats: Tensor
    pcd_feats: Tensor

    @property
    def sizes(self) -> tuple[int, int]:
        return self.pixel_indices.numel(), self.point_indices.numel()


def _best_first(indices: Tensor, scores: Tensor, limit: int | None) -> Tensor:
    """Distinct ``indices``, ordered by their best score (highest first), at most ``limit``."""
    uniq, inverse = torch.unique(indices, return_inverse=True)
    best = torch.full((uniq.numel(),), -float("inf"), dtype=scores.dtype, device=scores.device)
    best = best.scatter_reduce(0, inverse, scores, reduce="amax")
    order = torch.argsort(best, descending=True, stable=True)
    if limit is not None:
        order = order[:limit]
    return uniq[order]


def _uniform_subset(indices: Tensor, limit: int | None) -> Tensor:
    uniq = torch.unique(indices)
    if limit is not None and uniq.numel() > limit:
        uniq = uniq[torch.randperm(uniq.numel(), device=uniq.device)[:limit]]
    return uniq


def select_keypoints(
    out: MatrOutput, cloud: Tensor, source: str = "matches", max_keypoints: int | None = None
) -> Keypoints:
    """The pixels and points of one sample fed to the blind-PnP layer (``source``: see the module
    docstring); ``cloud (N, 3)`` is the sample's level-0 cloud (cloud frame)."""
    c, _, width = out.img_feats_f.shape
    if source == "matches":
        scores = out.corr_scores.detach()
        pix = _best_first(out.corr_pixel_indices, scores, max_keypoints)
        pts = _best_first(out.corr_point_indices, scores, max_keypoints)
    elif source == "patches":
        grid = out.patch_grid
        members = [
            grid.pixel_indices[level][local].reshape(-1)
            for level, _, local in grid.split(out.patch_corr_img)
        ]
        empty = torch.zeros(0, dtype=torch.long, device=out.img_feats_f.device)
        pix = _uniform_subset(torch.cat(members) if members else empty, max_keypoints)
        knn = out.pcd_patch_indices[out.patch_corr_pcd]
        pts = _uniform_subset(knn[out.pcd_patch_point_masks[out.patch_corr_pcd]], max_keypoints)
    else:
        raise InputError(
            "bpnp.keypoints", f"expected one of {', '.join(KEYPOINT_SOURCES)}, got {source!r}"
        )
    pixels = torch.stack([pix % width, torch.div(pix, width, rounding_mode="floor")], dim=-1)
    dtype = out.pcd_feats_f.dtype
    return Keypoints(
        pixel_indices=pix,
        pixels=pixels.to(dtype),
        point_indices=pts,
        points=cloud[pts].to(dtype),
        img_feats=out.img_feats_f.reshape(c, -1)[:, pix].t(),
        pcd_feats=out.pcd_feats_f[pts],
    )
