"""Rigid KPConv (Thomas et al., ICCV 2019) in plain PyTorch: gather + einsum, no compiled extension.

A KPConv at a query point ``q`` sums, over its radius neighbours ``x_h`` (padded rows ignored)
and kernel points ``k_j``, the linear influence ``max(0, 1 - |x_h - q - k_j| / sigma)`` times
``f_h @ W_j``, then divides by the number of neighbours (see ``normalization``), as the official
2D3D-MATR / vision3d layer does.

Kernel points (``kernel_points``) are KPConv's repulsion-optimised disposition, computed
deterministically: a fixed-seed run of the official potential optimisation (unit sphere, centre
point fixed, ``1/d`` repulsion plus a ``5 |x|^2`` radial potential, clipped normalised steps with
a decaying rate), best of ``restarts`` runs, rescaled so that the non-centre points lie at mean
distance ``0.66 * radius``. The official layer also turns each kernel by a random angle about z
and adds N(0, 0.01) noise (unit-radius units) per layer; ``jitter_seed`` reproduces that with a
seed (``None`` = the bare disposition).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import torch
from torch import Tensor, nn

from mincd_bench.errors import InputError

NORMALIZATIONS = ("positive", "valid")


@cache
def _optimised_disposition(kernel_size: int, restarts: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    chunks, have = [], 0
    while have < restarts * (kernel_size - 1):  # uniform in the ball |x|^2 < 0.5 (official init)
        cand = rng.uniform(-1.0, 1.0, (restarts * kernel_size, 3))
        cand = cand[(cand**2).sum(1) < 0.5]
        chunks.append(cand)
        have += len(cand)
    x = np.concatenate(chunks)[: restarts * (kernel_size - 1)].reshape(restarts, kernel_size - 1, 3)
    x = np.concatenate([np.zeros((restarts, 1, 3)), x], axis=1)  # point 0 fixed at the centre
    rate, old_norms = 1e-2, np.zeros((restarts, kernel_size))
    for _ in range(10000):
        diff = x[:, :, None] - x[:, None]  # [r, i, j] = x_i - x_j
        sq = (diff**2).sum(-1, keepdims=True)
        grads = (diff / (sq**1.5 + 1e-6)).sum(1) + 10.0 * x  # d/dx_j of sum 1/d + 5|x|^2
        norms = np.sqrt((grads**2).sum(-1))
        if np.max(np.abs(old_norms[:, 1:] - norms[:, 1:])) < 1e-5:
            break
        old_norms = norms
        step = np.minimum(rate * norms, 0.05)
        step[:, 0] = 0.0
        x = x - step[..., None] * grads / (norms[..., None] + 1e-6)
        rate *= 0.9995
    best = int(np.argmin(norms[:, 1:].max(1)))
    kp = x[best]
    kp = kp * (0.66 / np.linalg.norm(kp[1:], axis=1).mean())
    kp.setflags(write=False)
    return kp


def kernel_points(
    kernel_size: int = 15,
    radius: float = 1.0,
    jitter_seed: int | None = None,
    restarts: int = 16,
    seed: int = 0,
) -> np.ndarray:
    """KPConv kernel points ``(kernel_size, 3)`` float64, point 0 at the centre (before jitter).

    Args:
        kernel_size: number of kernel points (>= 2).
        radius: the KPConv radius; points lie at mean distance ``0.66 * radius`` from the centre.
        jitter_seed: ``None`` = the bare disposition; an int = the official per-layer random turn
            about z and N(0, 0.01) noise (unit-radius units), drawn from this seed.
        restarts, seed: the deterministic optimisation (best of ``restarts`` runs from ``seed``).
    """
    if kernel_size < 2:
        raise InputError("kernel_points: kernel_size", f"expected >= 2, found {kernel_size}")
    kp = np.array(_optimised_disposition(int(kernel_size), int(restarts), int(seed)))
    if jitter_seed is not None:
        rng = np.random.default_rng([int(jitter_seed), 7351])
        theta = rng.uniform(0.0, 2.0 * math.pi)
        c, s = math.cos(theta), math.sin(theta)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        kp = (kp + rng.normal(scale=0.01, size=kp.shape)) @ rot
    return kp * radius


class KPConv(nn.Module):
    """Rigid KPConv with linear influence.

    Args:
        in_channels, out_channels: feature widths.
        kernel_size: number of kernel points (15 in the paper).
        radius: KPConv radius (m): sets the kernel point spread (``0.66 * radius``); the
            neighbourhoods themselves come from the pyramid's radius search.
        sigma: influence distance (m) of each kernel point.
        bias: add a learnt bias (the official layer has one whenever the norm is GroupNorm).
        jitter_seed: see :func:`kernel_points` (``None`` = bare disposition).
        normalization: ``"positive"`` (official): divide by the number of neighbours whose
            feature sum is > 0; ``"valid"``: by the number of non-padded neighbours.
        count_channel: with ``"positive"``, count the neighbours whose feature in this channel
            is > 0 instead of their feature sum (the stem: the constant one of MATR's and the
            paper's inputs; on MATR's one-channel input the same count).
        chunk_rows: query rows per chunk when computing influences (bounds the ``(c, H, K)``
            temporaries).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        radius: float,
        sigma: float,
        bias: bool = True,
        jitter_seed: int | None = None,
        normalization: str = "positive",
        chunk_rows: int = 8192,
        count_channel: int | None = None,
    ):
        super().__init__()
        if normalization not in NORMALIZATIONS:
            raise InputError(
                "KPConv: normalization",
                f"expected one of {NORMALIZATIONS}, found {normalization!r}",
            )
        if radius <= 0 or sigma <= 0:
            raise InputError(
                "KPConv: radius/sigma", f"expected > 0, found radius={radius}, sigma={sigma}"
            )
        self.in_channels, self.out_channels, self.kernel_size = (
            in_channels,
            out_channels,
            kernel_size,
        )
        self.radius, self.sigma = float(radius), float(sigma)
        self.normalization, self.chunk_rows = normalization, int(chunk_rows)
        self.count_channel = count_channel
        self.weights = nn.Parameter(torch.empty(kernel_size, in_channels, out_channels))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        kp = kernel_points(kernel_size, radius, jitter_seed)
        self.register_buffer("kernel_points", torch.from_numpy(kp).float())
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """The official init: kaiming-uniform (a = sqrt 5) on the ``(K, C_in, C_out)`` tensor."""
        nn.init.kaiming_uniform_(self.weights, a=math.sqrt(5))
        if self.bias is not None:
            fan_in, _ = nn.init._calculate_fan_in_and_fan_out(self.weights)
            bound = 1.0 / math.sqrt(fan_in)
            nn.init.uniform_(self.bias, -bound, bound)

    def influences(self, q_points: Tensor, s_points: Tensor, neighbor_indices: Tensor) -> Tensor:
        """``(M, H, K)`` linear influences; padded neighbours get 0. Differentiable in the points
        only when they require grad (otherwise computed without a graph, chunked)."""
        pad = torch.cat([s_points, s_points.new_full((1, 3), 1e6)], 0)
        kp = self.kernel_points.to(q_points.dtype)
        kp_sq = kp.pow(2).sum(-1)
        need_graph = torch.is_grad_enabled() and (q_points.requires_grad or s_points.requires_grad)
        h = neighbor_indices.shape[1]
        rows = max(1, min(self.chunk_rows, (1 << 24) // max(1, h * self.kernel_size)))
        out = []
        with torch.set_grad_enabled(need_graph):
            for start in range(0, q_points.shape[0], rows):
                idx = neighbor_indices[start : start + rows]
                rel = (
                    pad.index_select(0, idx.reshape(-1)).view(*idx.shape, 3)
                    - q_points[start : start + rows, None]
                )
                # |rel - k|^2 expanded (one matmul, no (c, H, K, 3) temporary); padded rows stay
                # ~1e12
                sq = rel.pow(2).sum(-1, keepdim=True) - 2.0 * rel @ kp.t() + kp_sq  # (c, H, K)
                out.append(torch.clamp(1.0 - sq.clamp(min=0.0).sqrt() / self.sigma, min=0.0))
        if not out:
            return q_points.new_zeros(0, neighbor_indices.shape[1], self.kernel_size)
        return torch.cat(out, 0)

    def forward(
        self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbor_indices: Tensor
    ) -> Tensor:
        """KPConv.

        Args:
            q_points: ``(M, 3)`` query points.
            s_points: ``(N, 3)`` support points.
            s_feats: ``(N, C_in)`` support features.
            neighbor_indices: ``(M, H)`` int64 indices into ``s_points``, padded with ``N``.

        Returns:
            ``(M, C_out)`` query features.
        """
        n = s_points.shape[0]
        if s_feats.shape != (n, self.in_channels):
            raise InputError(
                "KPConv: s_feats",
                f"expected ({n}, {self.in_channels}), found {tuple(s_feats.shape)}",
            )
        if neighbor_indices.ndim != 2 or neighbor_indices.shape[0] != q_points.shape[0]:
            raise InputError(
                "KPConv: neighbor_indices",
                f"expected ({q_points.shape[0]}, H), found {tuple(neighbor_indices.shape)}",
            )
        infl = self.influences(q_points, s_points, neighbor_indices)  # (M, H, K)
        padded = torch.cat([s_feats, s_feats.new_zeros(1, self.in_channels)], 0)
        nbr_feats = padded.index_select(0, neighbor_indices.reshape(-1)).view(
            *neighbor_indices.shape, self.in_channels
        )
        weighted = torch.bmm(infl.transpose(1, 2), nbr_feats)  # (M, K, C_in)
        out = weighted.reshape(-1, self.kernel_size * self.in_channels) @ self.weights.reshape(
            -1, self.out_channels
        )
        if self.normalization == "positive":
            counted = (
                nbr_feats.sum(-1)
                if self.count_channel is None
                else nbr_feats[..., self.count_channel]
            )
            count = torch.gt(counted, 0.0).sum(-1)
        else:
            count = torch.lt(neighbor_indices, n).sum(-1)
        out = out / count.clamp(min=1).unsqueeze(1).to(out.dtype)
        if self.bias is not None:
            out = out + self.bias
        return out

    def extra_repr(self) -> str:
        return (
            f"kernel_size={self.kernel_size}, in_channels={self.in_channels}, "
            f"out_channels={self.out_channels}, radius={self.radius:g}, sigma={self.sigma:g}, "
            f"bias={self.bias is not None}, normalization={self.normalization}"
        )
