"""L_key (paper Eqs. 13-15): learning 3D keypoints K_P that mimic the 2D keypoints K_I.

Notation: K_I = ``{q}`` 2D keypoints (px), ``f_q`` / ``f_p`` the unit fine features of a keypoint
pixel / a cloud point, ``d`` their L2 distance (in [0, 2]).

- **Score** of a point (Eq. 15, per point): ``s_p = exp(-min_q d(f_q, f_p))``, i.e. the best
  ``exp(-d)`` over the 2D keypoints; p is a learned 3D keypoint when ``s_p >= s_th``
  (``s_th = e^-0.4``, so ``min_q d <= 0.4``). Eq. 15 writes the argmin per 2D keypoint; we
  follow the implementation paragraph (Sec. 3.3.2: "pre-compute the overlapping mask in P",
  an IoU of two sets in P) and Table 5, which counts ~8.4K learned 3D keypoints for ~10^3 2D
  keypoints, so the set lives in P. The minimum is found without gradient; its value is then
  recomputed from the selected pair, so the gradient is that of the selected distance.
- **Overlap mask** in P (Eq. 14, first indicator, pre-computed with the GT pose): ``b_p = 1`` iff
  p is visible in the image under T_gt by the depth-consistent rule of ``data prepare``'s overlap
  (:mod:`mincd_bench.geometry.visibility`: in front, on a valid depth pixel, ``|z - depth| <``
  ``mincd.visibility_tolerance``; occluded points are not in the overlap) and
  ``min_q ||q - pi(T_gt p)||^2 <= tau`` (tau in px^2): ``keypoint_pixel_distances(...) <= tau``.
- **K_P selection** (:func:`select_keypoints`): the paper's rule ``s_p >= s_th``, or
  (``mincd.keypoint_share``, the cpu profile) the ``round(share * N)`` best-scored points of the
  pair, ties to the lower index: a per-pair quantile of ``s_p``, which keeps Table 5's share of the
  cloud whatever the scores' scale (docs/mincd-calibration.md). Either way the result is one bool
  mask over P, and L_key, L_Chamfer and the Table 5 metrics all read that same mask.
- **L_key** (Eq. 14 as an IoU of two sets): with ``a_p = s_p * 1[p in K_P]`` (``1[s_p >= s_th]``
  under the paper's rule; under a share, the threshold is the pair's own quantile score),
  ``L_key = - sum_p a_p b_p / sum_p (a_p + b_p - a_p b_p)``, a negative soft IoU in [-1, 0]:
  the indicators of Eq. 14 have no gradient, so the learned set enters through its scores
  (raising the scores of learned keypoints inside the mask, lowering those outside it). It is
  0 (with a graph) when no point passes ``s_th`` and the mask is empty, and has no gradient
  to points below ``s_th`` (Eq. 14's second indicator).
- **Official demo variant** (``official_key_loss``): ``sum_r mean_p (s_p - m_r(p))^2`` with
  ``m_r`` the masks of points within ``r`` px of a keypoint (disks of radius 1 and 3 px).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from mincd_bench.geometry.camera import apply_transform, project
from mincd_bench.geometry.chamfer import nearest_neighbours
from mincd_bench.geometry.visibility import visible_mask
from mincd_bench.losses.zero import attached_zero


def _safe_norm(x: Tensor) -> Tensor:
    """``|x|`` over the last dim with a zero (not NaN) gradient at 0."""
    sq = (x * x).sum(-1)
    pos = sq > 0
    return torch.where(pos, torch.where(pos, sq, torch.ones_like(sq)).sqrt(), torch.zeros_like(sq))


def keypoint_scores(
    kp_feats: Tensor, pcd_feats: Tensor, chunk_size: int = 4096
) -> tuple[Tensor, Tensor]:
    """``s_p = exp(-min_q |f_q - f_p|)`` for unit ``kp_feats (M, C)`` and ``pcd_feats (N, C)``.

    Returns ``(scores (N,), nearest (N,) long)``: the score (differentiable in both feature sets
    through the selected pair) and the index of the best 2D keypoint. With M = 0 every score is 0.
    """
    n = pcd_feats.shape[0]
    if kp_feats.shape[0] == 0:
        zero = attached_zero(pcd_feats, dim=-1)
        return zero, torch.zeros(n, dtype=torch.long, device=pcd_feats.device)
    with torch.no_grad():
        # unit features: argmin |f_q - f_p| = argmax f_q . f_p
        nearest = (
            torch.cat(
                [
                    (pcd_feats[s : s + chunk_size] @ kp_feats.t()).argmax(1)
                    for s in range(0, n, chunk_size)
                ]
            )
            if n
            else torch.zeros(0, dtype=torch.long, device=pcd_feats.device)
        )
    dist = _safe_norm(kp_feats[nearest] - pcd_feats)
    return torch.exp(-dist), nearest


def keypoint_pixel_distances(
    keypoints: Tensor,
    points: Tensor,
    cloud_to_camera: Tensor,
    intrinsics: Tensor,
    depth: Tensor,
    tolerance: float,
) -> Tensor:
    """``(N,)`` squared px distance from ``pi(T p)`` to the nearest 2D keypoint; inf for points not
    visible in the image (:func:`mincd_bench.geometry.visibility.visible_mask` with ``depth (H, W)``
    m and ``tolerance`` m: behind the camera, outside it, on a depth hole or occluded) or without
    keypoints. ``keypoints (M, 2)`` (u, v), ``points (N, 3)`` cloud frame."""
    with torch.no_grad():
        pix, _ = project(
            apply_transform(points, cloud_to_camera.to(points.dtype)), intrinsics.to(points.dtype)
        )
        out = torch.full_like(pix[:, 0], float("inf"))
        seen = visible_mask(points, cloud_to_camera, depth, intrinsics, tolerance)
        if keypoints.shape[0] == 0 or not seen.any():
            return out
        kp = keypoints.to(pix.dtype)
        src = pix[seen]
        idx = nearest_neighbours(src[None], kp[None])[0]
        out[seen] = ((src - kp[idx]) ** 2).sum(-1)
        return out


def select_keypoints(
    scores: Tensor, threshold: float | None = None, share: float | None = None
) -> Tensor:
    """K_P as a bool mask ``(N,)`` over the cloud (no gradient): ``scores >= threshold`` (the
    paper's ``s_th``), or with ``share`` in (0, 1] the ``max(1, round(share * N))`` highest scores
    (a stable descending sort: among equal scores the lower index is kept). Exactly one of the two
    is given."""
    if (threshold is None) == (share is None):
        raise ValueError("select_keypoints: give exactly one of threshold and share")
    s = scores.detach()
    if share is None:
        return s >= threshold
    n = s.shape[0]
    out = torch.zeros(n, dtype=torch.bool, device=s.device)
    if n == 0:
        return out
    k = min(n, max(1, int(math.floor(float(share) * n + 0.5))))
    order = torch.sort(s, descending=True, stable=True).indices
    out[order[:k]] = True
    return out


def mask_share(mask: Tensor) -> float:
    """Share of the cloud's points in a bool mask ``(N,)`` (NaN for an empty cloud)."""
    return float(mask.sum()) / mask.numel() if mask.numel() else float("nan")


def keypoint_iou_loss(scores: Tensor, mask: Tensor, learned: Tensor | float) -> Tensor:
    """Eq. 14 as a negative soft IoU (module docstring): ``scores (N,)`` in (0, 1], ``mask (N,)``
    bool; ``learned``: K_P as a bool mask ``(N,)`` (:func:`select_keypoints`), or a score threshold
    ``s_th``."""
    if not isinstance(learned, Tensor):
        learned = select_keypoints(scores, threshold=float(learned))
    a = scores * learned.to(scores.dtype)
    b = mask.to(scores.dtype)
    inter = (a * b).sum()
    union = (a + b - a * b).sum()
    if union.detach() <= 0:
        return attached_zero(scores)
    return -inter / union


def keypoint_mse_loss(scores: Tensor, masks: list[Tensor]) -> Tensor:
    """Official demo variant: ``sum_r mean_p (s_p - m_r(p))^2`` over the given disk masks
    ``(N,)``."""
    total = attached_zero(scores)
    if scores.shape[0] == 0:
        return total
    for m in masks:
        total = total + ((scores - m.to(scores.dtype)) ** 2).mean()
    return total
