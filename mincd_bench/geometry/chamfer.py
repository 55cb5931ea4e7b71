"""Chamfer distance between two point sets (2D or 3D), memory-bounded by chunking.

``chamfer(x, y) = red_i d(x_i, NN_y(x_i)) + red_j d(y_j, NN_x(y_j))`` with ``red`` = mean or sum
over the (valid) points of each set, ``d`` the Euclidean distance or its square, optionally
truncated: ``min(d, truncation)`` (truncation in distance units, applied before squaring).

Memory: nearest neighbours are found under ``no_grad`` on row chunks of the pairwise distance
matrix (``chunk_size x N`` entries at a time, never ``M x N``); the distances that carry
gradients are then recomputed from the gathered neighbours, so the autograd graph holds
``O(M + N)`` values. The gradient is that of the distance to the selected neighbour (the
minimum is piecewise smooth; ties go to whichever index ``torch.min`` returns). For unsquared
distances the gradient at zero distance is 0.
"""

from __future__ import annotations

import torch

from mincd_bench.errors import InputError

_WHERE = "geometry.chamfer.chamfer_distance"


def nearest_neighbours(
    source: torch.Tensor,
    target: torch.Tensor,
    target_mask: torch.Tensor | None = None,
    chunk_size: int = 1024,
) -> torch.Tensor:
    """Index ``(B, M)`` into ``target (B, N, D)`` of each ``source (B, M, D)`` point's nearest
    neighbour.

    Computed without gradients, ``chunk_size`` source rows at a time. Masked-out targets
    (``target_mask`` False) are never chosen (with no valid target the index is meaningless).
    """
    with torch.no_grad():
        target_sq = (target * target).sum(-1)  # (B, N)
        if target_mask is not None:
            target_sq = torch.where(
                target_mask, target_sq, torch.full_like(target_sq, float("inf"))
            )
        out = []
        for start in range(0, source.shape[1], chunk_size):
            chunk = source[:, start : start + chunk_size]
            # |x|^2 is constant per row and does not change the argmin (min(): faster than argmin())
            d = torch.baddbmm(target_sq[:, None, :], chunk, target.transpose(1, 2), alpha=-2)
            out.append(d.min(-1).indices)
        if not out:
            return torch.zeros(source.shape[0], 0, dtype=torch.long, device=source.device)
        return torch.cat(out, dim=1)


def chamfer_distance(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    x_mask: torch.Tensor | None = None,
    y_mask: torch.Tensor | None = None,
    squared: bool = True,
    reduction: str = "mean",
    direction: str = "both",
    truncation: float | None = None,
    chunk_size: int = 1024,
) -> torch.Tensor:
    """Chamfer distance between ``x (B, M, D)`` and ``y (B, N, D)`` (or unbatched ``(M, D)``,
    ``(N, D)``).

    Args:
        x_mask, y_mask: ``(B, M)`` / ``(B, N)`` bool, True = valid point (padding otherwise).
        squared: use squared Euclidean distances (True) or plain distances (False).
        reduction: "mean" (over the valid points of each set) or "sum".
        direction: "both" (x->y plus y->x), "x_to_y" or "y_to_x".
        truncation: if given, each nearest-neighbour distance is ``min(d, truncation)``.
        chunk_size: source rows per chunk of the nearest-neighbour search.

    Returns:
        ``(B,)`` per batch item (a scalar for unbatched input). A direction whose source set has
        no valid point contributes 0; a source point with no valid target contributes
        ``truncation`` (an InputError without truncation).
    """
    unbatched = x.ndim == 2
    if unbatched:
        x, y = x[None], y[None]
        x_mask = None if x_mask is None else x_mask[None]
        y_mask = None if y_mask is None else y_mask[None]
    _check(x, y, x_mask, y_mask, reduction, direction, truncation, chunk_size)
    parts = []
    if direction in ("both", "x_to_y"):
        parts.append(_one_way(x, y, x_mask, y_mask, squared, reduction, truncation, chunk_size))
    if direction in ("both", "y_to_x"):
        parts.append(_one_way(y, x, y_mask, x_mask, squared, reduction, truncation, chunk_size))
    out = parts[0] if len(parts) == 1 else parts[0] + parts[1]
    return out[0] if unbatched else out


def _one_way(source, target, source_mask, target_mask, squared, reduction, truncation, chunk_size):
    idx = nearest_neighbours(source, target, target_mask, chunk_size)
    nearest = torch.gather(target, 1, idx[..., None].expand(-1, -1, target.shape[-1]))
    d2 = ((source - nearest) ** 2).sum(-1)
    if truncation is not None:
        d2 = d2.clamp_max(truncation**2)
        if target_mask is not None:
            d2 = torch.where(
                target_mask.any(1, keepdim=True), d2, torch.full_like(d2, truncation**2)
            )
    if squared:
        d = d2
    else:
        positive = d2 > 0
        d = torch.where(
            positive, torch.where(positive, d2, torch.ones_like(d2)).sqrt(), torch.zeros_like(d2)
        )
    if source_mask is not None:
        d = d * source_mask
        count = source_mask.sum(1).to(d.dtype)
    else:
        count = torch.full(d.shape[:1], d.shape[1], dtype=d.dtype, device=d.device)
    total = d.sum(1)
    if reduction == "sum":
        return total
    return torch.where(count > 0, total / count.clamp_min(1), torch.zeros_like(total))


def _check(x, y, x_mask, y_mask, reduction, direction, truncation, chunk_size):
    if x.ndim != 3 or y.ndim != 3 or x.shape[0] != y.shape[0] or x.shape[2] != y.shape[2]:
        raise InputError(
            _WHERE,
            f"x and y must be (B, M, D) and (B, N, D) with the same B and D, got {tuple(x.shape)} "
            f"and {tuple(y.shape)}",
        )
    if x.shape[2] not in (2, 3):
        raise InputError(_WHERE, f"points must be 2D or 3D, got D = {x.shape[2]}")
    if reduction not in ("mean", "sum"):
        raise InputError(_WHERE, f"reduction must be 'mean' or 'sum', got {reduction!r}")
    if direction not in ("both", "x_to_y", "y_to_x"):
        raise InputError(
            _WHERE, f"direction must be 'both', 'x_to_y' or 'y_to_x', got {direction!r}"
        )
    if truncation is not None and not truncation > 0:
        raise InputError(_WHERE, f"truncation must be > 0 or None, got {truncation}")
    if chunk_size < 1:
        raise InputError(_WHERE, f"chunk_size must be >= 1, got {chunk_size}")
    for name, pts, mask in (("x", x, x_mask), ("y", y, y_mask)):
        if mask is not None and tuple(mask.shape) != tuple(pts.shape[:2]):
            raise InputError(
                _WHERE,
                f"{name}_mask must have shape {tuple(pts.shape[:2])}, got {tuple(mask.shape)}",
            )
        if not torch.isfinite(pts).all():
            raise InputError(_WHERE, f"{name} contains NaN or inf")
    if truncation is None:
        x_any = _any_valid(x, x_mask)
        y_any = _any_valid(y, y_mask)
        bad = torch.zeros_like(x_any)
        if direction in ("both", "x_to_y"):
            bad |= x_any & ~y_any
        if direction in ("both", "y_to_x"):
            bad |= y_any & ~x_any
        if bad.any():
            raise InputError(
                _WHERE,
                "a batch item has source points but no valid target point (pass truncation to "
                "allow it)",
            )


def _any_valid(points, mask):
    if mask is None:
        return torch.full(
            points.shape[:1], points.shape[1] > 0, dtype=torch.bool, device=points.device
        )
    return mask.any(1)
