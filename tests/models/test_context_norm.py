"""BPnPNet's context-normalised feature head."""

from __future__ import annotations

import torch

from mincd_bench.models.context_norm import ContextNormNet


def test_context_norm_net_shapes_and_permutation_equivariance():
    torch.manual_seed(0)
    net = ContextNormNet(5, width=16, depth=2)
    x = torch.randn(1, 5, 12)
    y = net(x)
    perm = torch.randperm(12)
    assert y.shape == (1, 16, 12)
    torch.testing.assert_close(net(x[:, :, perm]), y[:, :, perm])
    assert (
        sum(p.numel() for p in ContextNormNet(128 + 2).parameters())
        == (130 + 1) * 128 + 12 * 3 * (128 + 1) * 128
    )  # conv_in + 36 convs, with biases
