"""BPnPNet's per-keypoint feature head (+BPnPNet's ``bpnp.feature_head: cne``)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class ContextNormNet(nn.Module):
    """BPnPNet's per-keypoint feature network (the context-normalised residual MLP of Yi et al.
    2018).

    ``(B, C_in, K) -> (B, width, K)``: a 1x1 convolution, then ``depth`` residual blocks
    ``x + relu(CN(conv(CN(conv(conv(x))))))`` of 1x1 convolutions, where CN is context
    normalisation (per-channel mean / variance over the K keypoints, eps 1e-3). Official sizes:
    width 128, depth 12.
    """

    def __init__(self, in_channels: int, width: int = 128, depth: int = 12):
        super().__init__()
        self.inp = nn.Conv1d(in_channels, width, 1)
        self.blocks = nn.ModuleList(
            nn.ModuleList([nn.Conv1d(width, width, 1) for _ in range(3)]) for _ in range(depth)
        )

    @staticmethod
    def _context_norm(x: Tensor) -> Tensor:
        return (x - x.mean(2, keepdim=True)) / torch.sqrt(
            x.var(2, keepdim=True, unbiased=False) + 1e-3
        )

    def forward(self, x: Tensor) -> Tensor:
        x = self.inp(x)
        for pre, conv1, conv2 in self.blocks:
            y = self._context_norm(conv1(pre(x)))
            y = self._context_norm(conv2(y))
            x = x + F.relu(y)
        return x
