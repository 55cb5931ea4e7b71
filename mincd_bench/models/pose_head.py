"""MinCD-Net's pose head: 2D and 3D keypoints -> ``cloud_to_camera`` (paper Sec. 3.3.2,
implementation details).

Per modality, the keypoint inputs are lifted to ``dim`` (128) features by a linear layer, go
through ONE point-transformer layer (vector self-attention over the ``neighbors`` nearest
keypoints, Zhao et al. 2021) with a residual connection, and are pooled to one global vector:

- 2D: input ``[bearing (3), image feature (C)]`` at each keypoint of K_I; positions = unit bearing
  vectors ``K^-1 [u, v, 1]^T / |.|`` (``bearings_only``: the input is the bearing alone).
- 3D: input ``[xyz (3), point feature (C)]`` at each keypoint of K_P; positions = xyz (cloud frame,
  m).

The two global vectors are concatenated (256) and an MLP [256 -> 128, ReLU, 128 -> 6] gives a
twist ``xi = (omega, v)``; ``T = se3_exp(xi)``. The last linear layer starts at zero, so the
untrained head predicts the identity (a fragment is expressed in its first camera's frame, so
the GT is near the identity); the paper does not say how it initialised the head.

Global pooling: mean (``pool="mean"``), as in the official demo code; the paper only says
"global features". ``pool="max"`` is the PointNet alternative.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mincd_bench.errors import InputError
from mincd_bench.geometry.se3 import se3_exp


def knn_indices(positions: Tensor, k: int, chunk_size: int = 2048) -> Tensor:
    """Indices ``(N, min(k, N))`` of each position's nearest positions (itself included), no
    gradient."""
    n = positions.shape[0]
    k = min(int(k), n)
    with torch.no_grad():
        sq = (positions * positions).sum(-1)
        out = []
        for start in range(0, n, chunk_size):
            chunk = positions[start : start + chunk_size]
            d = sq[None, :] - 2 * chunk @ positions.t()  # + |x|^2, constant per row
            out.append(d.topk(k, dim=1, largest=False).indices)
        return (
            torch.cat(out) if out else torch.zeros(0, k, dtype=torch.long, device=positions.device)
        )


class PointTransformerLayer(nn.Module):
    """Vector self-attention (Zhao et al., "Point Transformer", 2021, Eq. 3):

    ``y_i = sum_{j in kNN(i)} softmax_j( gamma(phi(x_i) - psi(x_j) + delta_ij) ) * (alpha(x_j) +
    delta_ij)``, ``delta_ij = theta(p_i - p_j)``; phi, psi, alpha linear; theta, gamma two linear
    layers with a ReLU; the softmax runs over the neighbours, per channel.
    """

    def __init__(self, dim: int, neighbors: int = 16):
        super().__init__()
        self.neighbors = int(neighbors)
        self.query, self.key, self.value = (
            nn.Linear(dim, dim),
            nn.Linear(dim, dim),
            nn.Linear(dim, dim),
        )
        self.position = nn.Sequential(nn.Linear(3, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.attention = nn.Sequential(
            nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim)
        )

    def forward(self, x: Tensor, positions: Tensor) -> Tensor:
        """``x (N, dim)``, ``positions (N, 3)`` -> ``(N, dim)``."""
        idx = knn_indices(positions, self.neighbors)
        delta = self.position(positions[:, None, :] - positions[idx])  # (N, k, dim)
        logits = self.attention(self.query(x)[:, None, :] - self.key(x)[idx] + delta)
        weights = torch.softmax(logits, dim=1)
        return (weights * (self.value(x)[idx] + delta)).sum(1)


class KeypointEncoder(nn.Module):
    """Linear lift -> one point-transformer layer (residual) -> global pooling:
    ``(N, in) -> (dim,)``."""

    def __init__(self, in_dim: int, dim: int = 128, neighbors: int = 16, pool: str = "mean"):
        super().__init__()
        if pool not in ("mean", "max"):
            raise InputError("mincd.pose_head.pool", f"expected mean or max, got {pool!r}")
        self.pool = pool
        self.lift = nn.Linear(in_dim, dim)
        self.layer = PointTransformerLayer(dim, neighbors)
        self.out = nn.Linear(dim, dim)

    def forward(self, inputs: Tensor, positions: Tensor) -> Tensor:
        x = self.lift(inputs)
        x = x + self.out(F.relu(self.layer(x, positions)))
        return x.mean(0) if self.pool == "mean" else x.max(0).values


def bearing_vectors(pixels: Tensor, intrinsics: Tensor) -> Tensor:
    """Unit bearings ``(M, 3)`` of pixels ``(M, 2)`` (u, v) through ``intrinsics (3, 3)`` (camera
    frame)."""
    ones = torch.ones_like(pixels[:, :1])
    rays = torch.linalg.solve(intrinsics, torch.cat([pixels, ones], dim=1).t()).t()
    return F.normalize(rays, dim=1)


class PoseHead(nn.Module):
    """The pose head (module docstring). ``PoseHead(image_channels, point_channels, ...)``.

    ``forward(bearings (M, 3), img_feats (M, C_i), points (N, 3), pcd_feats (N, C_p))``
    -> ``(xi (6,), cloud_to_camera (4, 4))``; M, N >= 1.
    """

    def __init__(
        self,
        image_channels: int,
        point_channels: int,
        dim: int = 128,
        hidden: int = 128,
        neighbors: int = 16,
        pool: str = "mean",
        bearings_only: bool = False,
    ):
        super().__init__()
        self.bearings_only = bool(bearings_only)
        self.encoder_2d = KeypointEncoder(
            3 + (0 if self.bearings_only else int(image_channels)), dim, neighbors, pool
        )
        self.encoder_3d = KeypointEncoder(3 + int(point_channels), dim, neighbors, pool)
        self.mlp = nn.Sequential(
            nn.Linear(2 * dim, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 6)
        )
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    @classmethod
    def from_config(cls, cfg) -> PoseHead:
        """From the full config (fine widths of ``model.image``/``model.point``,
        ``mincd.pose_head``)."""
        h = cfg.mincd.pose_head
        return cls(
            int(cfg.model.image.fine_channels),
            int(cfg.model.point.fine_channels),
            int(h.dim),
            int(h.hidden),
            int(h.neighbors),
            str(h.pool),
            bool(h.bearings_only),
        )

    def forward(
        self, bearings: Tensor, img_feats: Tensor, points: Tensor, pcd_feats: Tensor
    ) -> tuple[Tensor, Tensor]:
        if bearings.shape[0] == 0 or points.shape[0] == 0:
            raise InputError("PoseHead", "needs at least one 2D and one 3D keypoint")
        inputs_2d = bearings if self.bearings_only else torch.cat([bearings, img_feats], dim=1)
        g2 = self.encoder_2d(inputs_2d, bearings)
        g3 = self.encoder_3d(torch.cat([points, pcd_feats], dim=1), points)
        xi = self.mlp(torch.cat([g2, g3]))
        return xi, se3_exp(xi)
