"""KPConv-FPN point backbone of 2D3D-MATR (its ``PointBackbone`` on vision3d layers), plain PyTorch.

With ``i = init_channels`` and ``S = num_stages`` (paper: i = 64, S = 4), stage widths are
``w_s = 2**s * i`` (128, 256, 512, 1024):

- stage 1 (level 0): KPConv block ``in -> i``, residual block ``i -> 2i``;
- stage s >= 2 (level s-1): a strided residual block ``w_{s-1} -> w_{s-1}`` from level s-2
  (radius of level s-2, ``subsampling``; shortcut = neighbour max-pool), then residual blocks
  ``w_{s-1} -> w_s`` and ``w_s -> w_s`` at level s-1;
- decoder, level S-2 down to 0: upsample the coarser output to level l, concatenate the level-l
  encoder features, unary ``w_{l+2} + w_{l+1} -> w_{l+1}``; then a linear ``2i -> fine_channels``.

Residual blocks are ResNet bottlenecks (unary ``in -> out/4``, KPConv block ``out/4 -> out/4``,
unary ``out/4 -> out`` without activation, shortcut unary when widths differ, add, activation).
Every unary/KPConv is followed by GroupNorm (groups: at most 32 with >= 8 channels per group,
as vision3d picks them; 1 group when fewer than 16 channels) and LeakyReLU. KPConv radius at
level l is ``kpconv_radius * voxel_size * 2**l``, sigma ``kpconv_sigma * voxel_size * 2**l``.

Config switches (``model.point``), official values by default:
    leaky_slope: 0.2 -- vision3d's LeakyReLU default, which the official layers use.
    upsampling: ``interpolate`` -- inverse squared-distance weights over all ``upsampling``
        neighbours (official ``knn_interpolate_pack_mode``); ``nearest`` = copy the nearest.
    kernel_jitter: true -- per-layer turn + noise of the kernel points (official), seeded by
        the layer's index so every run builds the same kernels.
    kpconv_normalization: ``positive`` (official) or ``valid`` (see :class:`KPConv`).
"""

from __future__ import annotations

from itertools import count

import torch
from torch import Tensor, nn

from mincd_bench.errors import InputError
from mincd_bench.models.kpconv import KPConv
from mincd_bench.models.pyramid import PointPyramid

UPSAMPLINGS = ("interpolate", "nearest")


def group_count(channels: int) -> int:
    """GroupNorm groups as vision3d picks them: the largest of 32, 16, ..., 2 leaving >= 8 channels
    per group; 1 when none does (tiny widths, not in the paper profile)."""
    groups = 32
    while groups > 1 and not (channels % groups == 0 and channels // groups >= 8):
        groups //= 2
    return groups


class PackedGroupNorm(nn.GroupNorm):
    """GroupNorm over the points of one cloud: ``(N, C) -> (N, C)``."""

    def __init__(self, channels: int):
        super().__init__(group_count(channels), channels)

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x.t().unsqueeze(0)).squeeze(0).t()


class Unary(nn.Module):
    """Linear + GroupNorm (+ LeakyReLU when ``slope`` is not None): ``(N, C_in) -> (N, C_out)``."""

    def __init__(self, in_channels: int, out_channels: int, slope: float | None):
        super().__init__()
        self.mlp = nn.Linear(in_channels, out_channels)
        self.norm = PackedGroupNorm(out_channels)
        self.act = nn.LeakyReLU(slope) if slope is not None else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.norm(self.mlp(x)))


class KPConvBlock(nn.Module):
    """KPConv + GroupNorm + LeakyReLU."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        radius: float,
        sigma: float,
        slope: float,
        jitter_seed: int | None,
        normalization: str,
        count_channel: int | None = None,
    ):
        super().__init__()
        self.conv = KPConv(
            in_channels,
            out_channels,
            kernel_size,
            radius,
            sigma,
            bias=True,
            jitter_seed=jitter_seed,
            normalization=normalization,
            count_channel=count_channel,
        )
        self.norm = PackedGroupNorm(out_channels)
        self.act = nn.LeakyReLU(slope)

    def forward(
        self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbor_indices: Tensor
    ) -> Tensor:
        return self.act(self.norm(self.conv(q_points, s_points, s_feats, neighbor_indices)))


def gather(rows: Tensor, index: Tensor) -> Tensor:
    """``rows[index]`` through ``index_select`` (its backward, ``index_add``, is far faster on CPU
    than advanced indexing's ``index_put``): ``(R, C), (...) -> (..., C)``."""
    return rows.index_select(0, index.reshape(-1)).view(*index.shape, rows.shape[1])


def neighbor_maxpool(feats: Tensor, neighbor_indices: Tensor) -> Tensor:
    """``(M, C)`` max over each row's neighbours; padding rows count as zeros (official)."""
    padded = torch.cat([feats, feats.new_zeros(1, feats.shape[1])], 0)
    return gather(padded, neighbor_indices).max(1)[0]


class KPResidualBlock(nn.Module):
    """ResNet bottleneck around a KPConv block; ``strided`` max-pools the shortcut to the
    queries."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        radius: float,
        sigma: float,
        slope: float,
        jitter_seed: int | None,
        normalization: str,
        strided: bool = False,
    ):
        super().__init__()
        mid = out_channels // 4
        if mid < 1:
            raise InputError(
                "config model.point.init_channels",
                f"too small: a block of width {out_channels} needs >= 4 channels",
            )
        self.strided = strided
        self.unary1 = Unary(in_channels, mid, slope)
        self.conv = KPConvBlock(
            mid, mid, kernel_size, radius, sigma, slope, jitter_seed, normalization
        )
        self.unary2 = Unary(mid, out_channels, None)
        self.unary_shortcut = (
            Unary(in_channels, out_channels, None) if in_channels != out_channels else nn.Identity()
        )
        self.act = nn.LeakyReLU(slope)

    def forward(
        self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbor_indices: Tensor
    ) -> Tensor:
        residual = self.unary2(
            self.conv(q_points, s_points, self.unary1(s_feats), neighbor_indices)
        )
        shortcut = neighbor_maxpool(s_feats, neighbor_indices) if self.strided else s_feats
        return self.act(residual + self.unary_shortcut(shortcut))


def upsample(
    q_points: Tensor, s_points: Tensor, s_feats: Tensor, upsampling: Tensor, mode: str
) -> Tensor:
    """Features of ``s_points`` carried to ``q_points (N, 3)`` through ``upsampling (N, K)``
    (nearest first, padded with ``len(s_points)``): ``nearest`` copies column 0; ``interpolate``
    weights every valid neighbour by ``1 / (d^2 + 1e-8)``, normalised (vision3d), applied as one
    sparse ``(N, len(s_points))`` matrix product (no ``(N, K, C)`` temporary)."""
    n = s_points.shape[0]
    if mode == "nearest":
        return gather(
            torch.cat([s_feats, s_feats.new_zeros(1, s_feats.shape[1])], 0), upsampling[:, 0]
        )
    cols = torch.sort(upsampling, dim=1)[0]  # by support index, padding last: rows stay coalesced
    pts = torch.cat([s_points, s_points.new_zeros(1, 3)], 0)
    sq = (q_points.unsqueeze(1) - gather(pts, cols)).pow(2).sum(-1)  # (N, K)
    valid = torch.lt(cols, n)
    weights = valid.to(s_feats.dtype) / (sq.to(s_feats.dtype) + 1e-8)
    weights = weights / (weights.sum(1, keepdim=True) + 1e-8)
    rows = torch.arange(cols.shape[0], device=cols.device).unsqueeze(1).expand_as(cols)
    matrix = torch.sparse_coo_tensor(
        torch.stack([rows[valid], cols[valid]]),
        weights[valid],
        (cols.shape[0], n),
        is_coalesced=True,
        check_invariants=False,
        device=s_feats.device,
    )
    return torch.sparse.mm(matrix, s_feats)


class Decoder(Unary):
    """``Unary(cat[upsample(x), skip])`` with the linear applied before the (linear) upsampling:
    ``upsample(x @ W_up^T) + skip @ W_skip^T + b`` -- the same function and parameters as the
    official decoder unary, with far fewer multiply-adds on the fine level."""

    def __init__(self, up_channels: int, skip_channels: int, out_channels: int, slope: float):
        super().__init__(up_channels + skip_channels, out_channels, slope)
        self.up_channels = up_channels

    def forward(
        self,
        q_points: Tensor,
        s_points: Tensor,
        x: Tensor,
        skip: Tensor,
        upsampling: Tensor,
        mode: str,
    ) -> Tensor:
        w = self.mlp.weight
        y = upsample(q_points, s_points, x @ w[:, : self.up_channels].t(), upsampling, mode)
        y = torch.addmm(y, skip, w[:, self.up_channels :].t()) + self.mlp.bias
        return self.act(self.norm(y))


def _require(cfg, key: str):
    try:
        return cfg[key]
    except KeyError as err:
        raise InputError(
            f"config model.point.{key}", "missing (needed by the point backbone)"
        ) from err


class PointBackbone(nn.Module):
    """KPConv-FPN (see the module docstring).

    Args:
        cfg_point: the ``model.point`` config section (in_channels, num_stages, voxel_size,
            kernel_size, kpconv_radius, kpconv_sigma, init_channels, coarse_channels =
            ``2**num_stages * init_channels``, fine_channels; switches as documented above).
    """

    def __init__(self, cfg_point):
        super().__init__()
        in_ch = int(_require(cfg_point, "in_channels"))
        self.num_stages = stages = int(_require(cfg_point, "num_stages"))
        voxel = float(_require(cfg_point, "voxel_size"))
        ksize = int(_require(cfg_point, "kernel_size"))
        radius0 = float(_require(cfg_point, "kpconv_radius")) * voxel
        sigma0 = float(_require(cfg_point, "kpconv_sigma")) * voxel
        init = int(_require(cfg_point, "init_channels"))
        self.coarse_channels = int(_require(cfg_point, "coarse_channels"))
        self.fine_channels = int(_require(cfg_point, "fine_channels"))
        slope = float(_require(cfg_point, "leaky_slope"))
        self.upsampling = str(_require(cfg_point, "upsampling"))
        jitter = bool(_require(cfg_point, "kernel_jitter"))
        norm = str(_require(cfg_point, "kpconv_normalization"))
        if stages < 1:
            raise InputError("config model.point.num_stages", f"expected >= 1, found {stages}")
        if self.upsampling not in UPSAMPLINGS:
            raise InputError(
                "config model.point.upsampling",
                f"expected one of {UPSAMPLINGS}, found {self.upsampling!r}",
            )
        widths = [2**s * init for s in range(1, stages + 1)]
        if self.coarse_channels != widths[-1]:
            raise InputError(
                "config model.point.coarse_channels",
                f"expected 2**num_stages * init_channels = {widths[-1]}, found "
                f"{self.coarse_channels}",
            )
        seeds = count()

        def kw(level: int) -> dict:
            return dict(
                kernel_size=ksize,
                radius=radius0 * 2**level,
                sigma=sigma0 * 2**level,
                slope=slope,
                jitter_seed=next(seeds) if jitter else None,
                normalization=norm,
            )

        self.stem = KPConvBlock(
            in_ch, init, **kw(0), count_channel=0
        )  # the input's first feature is the constant one
        self.encoders = nn.ModuleList([nn.ModuleList([KPResidualBlock(init, widths[0], **kw(0))])])
        for s in range(1, stages):  # stage s+1 on level s
            self.encoders.append(
                nn.ModuleList(
                    [
                        KPResidualBlock(widths[s - 1], widths[s - 1], **kw(s - 1), strided=True),
                        KPResidualBlock(widths[s - 1], widths[s], **kw(s)),
                        KPResidualBlock(widths[s], widths[s], **kw(s)),
                    ]
                )
            )
        # decoders[i] produces level i (i = S-2 .. 0) from level i+1
        self.decoders = nn.ModuleList(
            [Decoder(widths[i + 1], widths[i], widths[i], slope) for i in range(stages - 1)]
        )
        self.out_proj = nn.Linear(widths[0], self.fine_channels)

    def forward(self, feats: Tensor, pyramid: PointPyramid) -> tuple[Tensor, Tensor]:
        """``feats (N0, C_in)`` on ``pyramid`` ->
        ``(coarse (N_last, coarse_channels), fine (N0, fine_channels))``."""
        if pyramid.num_levels != self.num_stages:
            raise InputError(
                "PointBackbone: pyramid",
                f"expected {self.num_stages} levels, found {pyramid.num_levels}",
            )
        pts, nbrs = pyramid.points, pyramid.neighbors
        if feats.ndim != 2 or feats.shape[0] != pts[0].shape[0]:
            raise InputError(
                "PointBackbone: feats",
                f"expected ({pts[0].shape[0]}, C_in), found {tuple(feats.shape)}",
            )
        x = self.stem(pts[0], pts[0], feats, nbrs[0])
        x = self.encoders[0][0](pts[0], pts[0], x, nbrs[0])
        skips = [x]
        for s in range(1, self.num_stages):
            down, *same = self.encoders[s]
            x = down(pts[s], pts[s - 1], x, pyramid.subsampling[s - 1])
            for block in same:
                x = block(pts[s], pts[s], x, nbrs[s])
            skips.append(x)
        coarse = x
        for level in range(self.num_stages - 2, -1, -1):
            x = self.decoders[level](
                pts[level],
                pts[level + 1],
                x,
                skips[level],
                pyramid.upsampling[level],
                self.upsampling,
            )
        return coarse, self.out_proj(x)
