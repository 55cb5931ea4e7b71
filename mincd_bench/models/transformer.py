"""The coarse cross-modal transformer of 2D3D-MATR: Fourier positional embedding + [self, cross]
blocks.

Image tokens (the 1/8 map resized to ``image_tokens``) and point tokens (stage-4 nodes) are
projected to ``hidden_dim``, get a Fourier embedding of their position (normalised pixel
coordinates in [0, 1] / centred node coordinates in metres), then pass the blocks. One layer
per block serves both modalities (shared weights, as in the official ``fusion_module.py``):

- ``self``:  img <- attn(img, img);  pcd <- attn(pcd, pcd)
- ``cross``: img <- attn(img, pcd);  pcd <- attn(pcd, img_updated)

A layer is post-norm: ``x = LN(x + W_o MHA(x, y))``, then ``x = LN(x + FFN(x))`` with FFN =
Linear(d, 2d) -> ReLU -> Linear(2d, d). One output projection is shared by both modalities.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from mincd_bench.errors import InputError


class FourierEmbedding(nn.Module):
    """``x (..., D) -> [x, sin(2^k x), cos(2^k x) for k < L] (..., D (2L + 1))`` (no pi factor, as
    the official)."""

    def __init__(self, length: int):
        super().__init__()
        self.length = length

    def out_dim(self, in_dim: int) -> int:
        return in_dim * (2 * self.length + 1)

    def forward(self, x: Tensor) -> Tensor:
        factors = 2.0 ** torch.arange(self.length, dtype=x.dtype, device=x.device)
        thetas = (x[..., None, :] * factors[:, None]).flatten(-2)  # (..., L*D)
        return torch.cat([x, thetas.sin(), thetas.cos()], dim=-1)


class MultiHeadAttention(nn.Module):
    """Scaled dot-product attention over ``heads`` heads:
    ``(q (B, N, d), kv (B, M, d)) -> (B, N, d)``."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise InputError(
                "model.transformer", f"hidden_dim {dim} is not divisible by num_heads {heads}"
            )
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(dim, dim)
        self.v = nn.Linear(dim, dim)

    def forward(self, query: Tensor, memory: Tensor, memory_mask: Tensor | None = None) -> Tensor:
        b, n, d = query.shape
        h, c = self.heads, d // self.heads
        q = self.q(query).view(b, n, h, c).transpose(1, 2)  # (B, h, N, c)
        k = self.k(memory).view(b, -1, h, c).transpose(1, 2)
        v = self.v(memory).view(b, -1, h, c).transpose(1, 2)
        scores = q @ k.transpose(-1, -2) / math.sqrt(c)  # (B, h, N, M)
        if memory_mask is not None:  # True = attend
            scores = scores.masked_fill(~memory_mask[:, None, None, :], float("-inf"))
        return (scores.softmax(-1) @ v).transpose(1, 2).reshape(b, n, d)


class TransformerLayer(nn.Module):
    """Post-norm attention layer + feed-forward (ReLU, 2x expansion)."""

    def __init__(self, dim: int, heads: int, dropout: float = 0.0):
        super().__init__()
        self.attention = MultiHeadAttention(dim, heads)
        self.attn_out = nn.Linear(dim, dim)
        self.attn_norm = nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, 2 * dim), nn.ReLU(), nn.Linear(2 * dim, dim))
        self.ffn_norm = nn.LayerNorm(dim)
        self.dropout = nn.Dropout(dropout) if dropout else nn.Identity()

    def forward(self, x: Tensor, memory: Tensor, memory_mask: Tensor | None = None) -> Tensor:
        x = self.attn_norm(x + self.dropout(self.attn_out(self.attention(x, memory, memory_mask))))
        return self.ffn_norm(x + self.dropout(self.ffn(x)))


class CoarseTransformer(nn.Module):
    """Cross-modal fusion of image and point tokens.

    Args:
        img_in_dim, pcd_in_dim: input feature widths (image 1/8 map, stage-4 point features).
        hidden_dim, output_dim: token width inside / after the transformer.
        num_heads: attention heads.
        blocks: sequence of ``"self"`` / ``"cross"``.
        fourier_length: L of the Fourier embedding (10, official); ``None`` disables embeddings.
        dropout: dropout rate inside the layers (0 = none, official).

    ``forward(img_feats (B, P, Ci), img_pixels (B, P, 2), pcd_feats (B, M, Cp), pcd_points (B, M,
    3), img_mask=None (B, P) bool, pcd_mask=None (B, M) bool; True = real token)
    -> (img (B, P, output_dim), pcd (B, M, output_dim))``. Pixels are normalised to [0, 1];
    points in metres (centred on their mean here).
    """

    def __init__(
        self,
        img_in_dim: int,
        pcd_in_dim: int,
        hidden_dim: int,
        output_dim: int,
        num_heads: int,
        blocks: list[str],
        fourier_length: int | None = 10,
        dropout: float = 0.0,
    ):
        super().__init__()
        bad = [b for b in blocks if b not in ("self", "cross")]
        if bad or not blocks:
            raise InputError(
                "model.transformer.blocks",
                f"expected a non-empty list of 'self'/'cross', got {blocks}",
            )
        self.blocks = list(blocks)
        self.img_in = nn.Linear(img_in_dim, hidden_dim)
        self.pcd_in = nn.Linear(pcd_in_dim, hidden_dim)
        if fourier_length:
            self.embedding = FourierEmbedding(fourier_length)
            self.img_pos = nn.Linear(self.embedding.out_dim(2), hidden_dim)
            self.pcd_pos = nn.Linear(self.embedding.out_dim(3), hidden_dim)
        else:
            self.embedding = None
        self.layers = nn.ModuleList(
            TransformerLayer(hidden_dim, num_heads, dropout) for _ in blocks
        )
        self.out = nn.Linear(hidden_dim, output_dim)

    @classmethod
    def from_config(cls, cfg) -> CoarseTransformer:
        """From the full config (``cfg.model.transformer``, image/point coarse widths)."""
        t = cfg.model.transformer
        return cls(
            cfg.model.image.coarse_channels,
            cfg.model.point.coarse_channels,
            t.hidden_dim,
            t.output_dim,
            t.num_heads,
            t.blocks,
            t.fourier_length,
            float(t.dropout),
        )

    def forward(
        self,
        img_feats: Tensor,
        img_pixels: Tensor,
        pcd_feats: Tensor,
        pcd_points: Tensor,
        img_mask: Tensor | None = None,
        pcd_mask: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        img = self.img_in(img_feats)
        pcd = self.pcd_in(pcd_feats)
        if self.embedding is not None:
            img = img + self.img_pos(self.embedding(img_pixels))
            centred = pcd_points - pcd_points.mean(dim=1, keepdim=True)
            pcd = pcd + self.pcd_pos(self.embedding(centred))
        for kind, layer in zip(self.blocks, self.layers, strict=False):
            if kind == "self":
                img = layer(img, img, img_mask)
                pcd = layer(pcd, pcd, pcd_mask)
            else:
                img = layer(img, pcd, pcd_mask)
                pcd = layer(pcd, img, img_mask)
        return self.out(img), self.out(pcd)


def token_pixels(height: int, width: int, dtype=torch.float32, device=None) -> Tensor:
    """Normalised ``(u, v)`` in [0, 1] of an ``height x width`` token grid, row-major:
    ``(height*width, 2)``.

    ``linspace(0, 1)`` along each axis (the official ``create_meshgrid(normalized=True)``, there
    in (row, col) order; the order is immaterial to the learned projection).
    """
    v = torch.linspace(0.0, 1.0, height, dtype=dtype, device=device)
    u = torch.linspace(0.0, 1.0, width, dtype=dtype, device=device)
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack([uu, vv], dim=-1).reshape(-1, 2)
