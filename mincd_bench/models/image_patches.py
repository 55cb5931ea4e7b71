"""Multi-scale image patches of 2D3D-MATR and their ground-truth overlaps with point patches.

The image is cut into ``h x w`` blocks at each scale (paper: 24x32, 12x16, 6x8 = 1008 patches
on 480x640). Each patch lists its pixels at a stride (2, official: every other row and column of
the block); those pixels are the patch's members for the GT overlaps and for fine matching.
Patches are numbered level by level, row-major inside a level (the order of the flattened
feature maps). Pixels are ``(u, v)``; flat pixel index = ``v * W + u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from scipy.spatial import cKDTree
from torch import Tensor

from mincd_bench.errors import InputError
from mincd_bench.geometry.camera import backproject


def check_patch_config(
    image_size, image_tokens, patch_scales, stride: int = 2
) -> list[tuple[int, int]]:
    """Validates the patch scales against the image and token grid; returns them as tuples.

    Rules: ``patch_scales[0] == image_tokens`` (level 0 is the token grid); each next scale is
    ``ceil`` of half the previous (the feature pyramid halves with strided convolutions); the
    image size is divisible by every scale; every block holds at least one strided pixel.
    Raises InputError naming the config key and the offending value.
    """
    height, width = (int(x) for x in image_size)
    scales = [tuple(int(x) for x in s) for s in patch_scales]
    where = "model.matching.patch_scales"
    if not scales or any(len(s) != 2 or min(s) < 1 for s in scales):
        raise InputError(
            where, f"expected a non-empty list of [h, w] with h, w >= 1, got {patch_scales}"
        )
    if tuple(int(x) for x in image_tokens) != scales[0]:
        raise InputError(
            where,
            f"the first scale {list(scales[0])} must equal model.transformer.image_tokens "
            f"{list(image_tokens)}",
        )
    for prev, cur in zip(scales, scales[1:], strict=False):
        want = (math.ceil(prev[0] / 2), math.ceil(prev[1] / 2))
        if cur != want:
            raise InputError(
                where, f"scale {list(cur)} after {list(prev)} must be {list(want)} (halving)"
            )
    for h, w in scales:
        if height % h or width % w:
            raise InputError(
                where,
                f"image size {height}x{width} (data.image_size) is not divisible by scale {h}x{w}",
            )
    if stride < 1:
        raise InputError("model.matching.patch_pixel_stride", f"expected >= 1, got {stride}")
    return scales


def patch_pixel_indices(height: int, width: int, scale, stride: int = 1, device=None) -> Tensor:
    """Flat pixel indices of each patch at one scale: ``(h*w, ceil(bh/stride) * ceil(bw/stride))``.

    Block ``(bh, bw) = (height/h, width/w)``; rows of the output are patches (row-major), columns
    the block's pixels at ``stride`` (row-major inside the block, starting at its top-left pixel).
    """
    h, w = scale
    bh, bw = height // h, width // w
    idx = torch.arange(height * width, device=device).view(h, bh, w, bw).permute(0, 2, 1, 3)
    return idx[..., ::stride, ::stride].reshape(h * w, -1)


def flat_to_pixels(flat: Tensor, width: int) -> Tensor:
    """Flat pixel indices ``(...)`` -> ``(u, v)`` ``(..., 2)`` long."""
    return torch.stack([flat % width, torch.div(flat, width, rounding_mode="floor")], dim=-1)


@dataclass
class ImagePatchGrid:
    """The multi-scale patch partition of one image size.

    Attributes:
        height, width: image size.
        scales: ``[(h, w)]`` per level.
        pixel_indices: per level ``(h*w, K_l)`` flat pixel indices (strided members).
        offsets: global index of each level's first patch.
        levels: ``(P,)`` level of every global patch.
    """

    height: int
    width: int
    scales: list[tuple[int, int]]
    pixel_indices: list[Tensor]
    offsets: list[int]
    levels: Tensor

    @property
    def num_patches(self) -> int:
        return int(self.levels.numel())

    @classmethod
    def build(cls, height: int, width: int, scales, stride: int = 2, device=None) -> ImagePatchGrid:
        scales = [tuple(s) for s in scales]
        indices = [patch_pixel_indices(height, width, s, stride, device) for s in scales]
        sizes = [s[0] * s[1] for s in scales]
        offsets = [sum(sizes[:i]) for i in range(len(sizes))]
        levels = torch.cat(
            [torch.full((n,), i, dtype=torch.long, device=device) for i, n in enumerate(sizes)]
        )
        return cls(height, width, scales, indices, offsets, levels)

    def split(self, patch_indices: Tensor) -> list[tuple[int, Tensor, Tensor]]:
        """Groups global patch indices by level:
        ``[(level, positions into the input, local indices)]``."""
        out = []
        lv = self.levels[patch_indices]
        for level in range(len(self.scales)):
            pos = torch.nonzero(lv == level, as_tuple=True)[0]
            if pos.numel():
                out.append((level, pos, patch_indices[pos] - self.offsets[level]))
        return out


@dataclass
class PatchOverlaps:
    """GT 2D-3D patch pairs: every pair with both overlap ratios > 0.

    Attributes (``C`` pairs):
        img_indices: ``(C,)`` global image patch index; pcd_indices: ``(C,)`` point patch (node)
            index.
        img_overlaps: ``(C,)`` share of the image patch's valid pixels that have a matching point
            in the point patch; pcd_overlaps: ``(C,)`` share of the point patch's points that have
            a matching pixel in the image patch (match: 3D distance < radius_3d AND 2D distance <
            radius_2d, to the nearest 3D neighbour).
    """

    img_indices: Tensor
    pcd_indices: Tensor
    img_overlaps: Tensor
    pcd_overlaps: Tensor

    @property
    def min_overlaps(self) -> Tensor:
        return torch.minimum(self.img_overlaps, self.pcd_overlaps)

    @property
    def max_overlaps(self) -> Tensor:
        return torch.maximum(self.img_overlaps, self.pcd_overlaps)

    def dense(self, num_img: int, num_pcd: int, which: str = "min") -> Tensor:
        """``(num_img, num_pcd)`` matrix of the ``min``/``max``/``img``/``pcd`` overlaps (0
        elsewhere)."""
        values = {
            "min": self.min_overlaps,
            "max": self.max_overlaps,
            "img": self.img_overlaps,
            "pcd": self.pcd_overlaps,
        }[which]
        out = values.new_zeros(num_img, num_pcd)
        out[self.img_indices, self.pcd_indices] = values
        return out


def _first_per_key(key: Tensor) -> Tensor:
    """Positions of the first entry of each distinct ``key`` (entries pre-sorted by distance)."""
    order = torch.sort(key, stable=True)[1]
    k = key[order]
    first = torch.ones_like(k, dtype=torch.bool)
    first[1:] = k[1:] != k[:-1]
    return order[first]


def _radius_pairs(a: Tensor, b: Tensor, radius: float) -> tuple[Tensor, Tensor, Tensor]:
    """All ``(i, j, |a_i - b_j|)`` with distance < ``radius``, sorted by distance (scipy cKDTree,
    CPU)."""
    ta = cKDTree(a.detach().cpu().double().numpy())
    tb = cKDTree(b.detach().cpu().double().numpy())
    coo = ta.sparse_distance_matrix(tb, radius, output_type="coo_matrix")
    keep = coo.data < radius
    row, col, dist = coo.row[keep], coo.col[keep], coo.data[keep]
    order = dist.argsort(kind="stable")
    to = lambda x, dt: torch.as_tensor(x[order], dtype=dt, device=a.device)  # noqa: E731
    return to(row, torch.long), to(col, torch.long), to(dist, a.dtype)


@torch.no_grad()
def patch_overlaps(
    grid: ImagePatchGrid,
    depth: Tensor,
    intrinsics: Tensor,
    img_patch_masks: Tensor,
    pcd_points: Tensor,
    pcd_pixels: Tensor,
    patch_indices: Tensor,
    patch_point_masks: Tensor,
    pcd_patch_masks: Tensor,
    radius_3d: float,
    radius_2d: float,
) -> PatchOverlaps:
    """GT overlaps between every image patch of ``grid`` and every point patch (2D3D-MATR's rule).

    Args:
        grid: the image patches (members: their strided pixels).
        depth: ``(H, W)`` metres (0 = invalid); intrinsics ``(3, 3)``: pixels are back-projected
            with them. img_patch_masks ``(P,)``: image patches that may pair.
        pcd_points: ``(N, 3)`` the cloud in the camera frame (m); pcd_pixels ``(N, 2)`` (u, v) its
            projections.
        patch_indices: ``(M, Kc)`` member point indices of each point patch (padding = ``N``);
            patch_point_masks ``(M, Kc)`` real members; pcd_patch_masks ``(M,)`` valid patches.
        radius_3d, radius_2d: match radii (m, px).

    For a pair (image patch i, point patch p), every valid-depth pixel of i takes its nearest
    member of p in 3D and counts if that 3D distance < ``radius_3d`` and the 2D distance from the
    pixel to the point's projection < ``radius_2d``; the image overlap is the share of i's valid
    pixels that count. Likewise, the point overlap is the share of p's members whose nearest
    valid pixel of i passes both tests. Pairs with both overlaps > 0 and both patches valid are
    returned (global image patch indices). Nearest neighbours are taken among valid members only
    (the official code lets padding and depth-less pixels compete and then rejects them, which
    can only differ when such an entry is the nearest). Computed exactly from one radius search:
    a nearest neighbour that passes the 3D test is the nearest member within ``radius_3d``; the
    official enclosing-sphere pre-filter only skips pairs without overlap.
    """
    height, width = grid.height, grid.width
    dtype, device = pcd_points.dtype, pcd_points.device
    m = patch_indices.shape[0]
    flat_depth = depth.reshape(-1).to(dtype)
    members = torch.unique(torch.cat([i.reshape(-1) for i in grid.pixel_indices]))
    members = members[flat_depth[members] > 0]  # valid strided pixels (any level)
    real = torch.nonzero(
        patch_point_masks & pcd_patch_masks[:, None], as_tuple=False
    )  # (R, 2) node, slot
    empty = PatchOverlaps(
        *(torch.zeros(0, dtype=torch.long, device=device),) * 2,
        *(torch.zeros(0, dtype=dtype, device=device),) * 2,
    )
    if members.numel() == 0 or real.numel() == 0:
        return empty
    uv = flat_to_pixels(members, width).to(dtype)
    img_pts = backproject(uv, flat_depth[members], intrinsics.to(dtype))
    node, point = real[:, 0], patch_indices[real[:, 0], real[:, 1]]
    a, r, _ = _radius_pairs(img_pts, pcd_points[point], radius_3d)  # sorted by 3D distance
    pa, pn, pb = members[a], node[r], point[r]  # pixel (flat), node, point of each close pair
    ok2d = torch.linalg.norm(uv[a] - pcd_pixels[pb], dim=-1) < radius_2d
    near_img = _first_per_key(a * m + pn)  # each pixel's nearest member of each node (level-free)
    owner = torch.full((height * width,), -1, dtype=torch.long, device=device)
    valid_px = torch.zeros(height * width, dtype=torch.bool, device=device)
    valid_px[members] = True
    node_sizes = patch_point_masks.sum(1).to(dtype)
    parts = []
    for level, idx in enumerate(grid.pixel_indices):
        p_l, off = idx.shape[0], grid.offsets[level]
        owner.fill_(-1)
        owner[idx.reshape(-1)] = torch.arange(p_l, device=device).repeat_interleave(idx.shape[1])
        patch = owner[pa]
        inl = patch >= 0
        sel = near_img[inl[near_img] & ok2d[near_img]]
        count_i = torch.bincount(patch[sel] * m + pn[sel], minlength=p_l * m)
        cand = torch.nonzero(inl, as_tuple=True)[0]
        near_pcd = cand[
            _first_per_key(pb[cand] * p_l + patch[cand])
        ]  # each point's nearest pixel per patch
        sel = near_pcd[ok2d[near_pcd]]
        count_p = torch.bincount(patch[sel] * m + pn[sel], minlength=p_l * m)
        keep = (count_i > 0) & (count_p > 0)
        keep &= (img_patch_masks[off : off + p_l][:, None] & pcd_patch_masks[None, :]).reshape(-1)
        keep = torch.nonzero(keep, as_tuple=True)[0]
        ii, pp = torch.div(keep, m, rounding_mode="floor"), keep % m
        img_sizes = valid_px[idx[ii]].sum(1).to(dtype)
        parts.append(
            PatchOverlaps(
                ii + off,
                pp,
                count_i[keep].to(dtype) / img_sizes,
                count_p[keep].to(dtype) / node_sizes[pp],
            )
        )
    return concat_overlaps(parts)


def concat_overlaps(parts: list[PatchOverlaps]) -> PatchOverlaps:
    """Concatenates per-level overlaps (indices must already be global)."""
    return PatchOverlaps(
        *(
            torch.cat([getattr(p, f) for p in parts])
            for f in ("img_indices", "pcd_indices", "img_overlaps", "pcd_overlaps")
        )
    )
