"""MinCD-Net pose head: shapes, gradients into every input feature, a rigid output, the identity at
init."""

from __future__ import annotations

import pytest
import torch

from mincd_bench.config import load_config
from mincd_bench.errors import InputError
from mincd_bench.models.pose_head import (
    PointTransformerLayer,
    PoseHead,
    bearing_vectors,
    knn_indices,
)


def _inputs(m=40, n=60, c=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    pix = torch.rand(m, 2, generator=g) * torch.tensor([64.0, 48.0])
    k = torch.tensor([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    return (
        bearing_vectors(pix, k),
        torch.randn(m, c, generator=g).requires_grad_(),
        torch.randn(n, 3, generator=g),
        torch.randn(n, c, generator=g).requires_grad_(),
    )


def test_knn_matches_brute_force():
    pts = torch.randn(50, 3, generator=torch.Generator().manual_seed(1))
    idx = knn_indices(pts, 5, chunk_size=7)
    brute = torch.cdist(pts, pts).topk(5, largest=False).indices
    assert torch.equal(idx.sort(1).values, brute.sort(1).values)
    assert (idx[:, 0] == torch.arange(50)).all()  # itself first
    assert knn_indices(pts[:3], 16).shape == (3, 3)  # k capped at N


def test_bearings_are_unit_rays_through_the_pixels():
    k = torch.tensor([[50.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])
    pix = torch.tensor([[31.5, 23.5], [81.5, 83.5]])
    b = bearing_vectors(pix, k)
    torch.testing.assert_close(b.norm(dim=1), torch.ones(2))
    torch.testing.assert_close(b[0], torch.tensor([0.0, 0.0, 1.0]))
    torch.testing.assert_close(b[1] / b[1, 2], torch.tensor([1.0, 1.0, 1.0]))


def test_point_transformer_layer_is_permutation_equivariant():
    torch.manual_seed(0)
    layer = PointTransformerLayer(16, neighbors=4)
    x, pos = torch.randn(20, 16), torch.randn(20, 3)
    perm = torch.randperm(20)
    torch.testing.assert_close(layer(x, pos)[perm], layer(x[perm], pos[perm]), atol=1e-5, rtol=1e-5)


def test_pose_head_shapes_identity_init_and_config():
    head = PoseHead.from_config(load_config("smoke"))
    assert head.encoder_2d.lift.in_features == 3 + 128 and head.mlp[0].in_features == 256
    assert head.mlp[0].out_features == 128 and head.mlp[-1].out_features == 6
    b, f2, p, f3 = _inputs(c=128)
    xi, t = head(b, f2, p, f3)
    assert xi.shape == (6,) and t.shape == (4, 4)
    torch.testing.assert_close(t, torch.eye(4))  # zero-initialised last layer


@pytest.mark.parametrize("pool", ["mean", "max"])
def test_pose_head_output_is_rigid_and_gradients_reach_all_inputs(pool):
    torch.manual_seed(0)
    head = PoseHead(8, 8, dim=16, hidden=16, neighbors=4, pool=pool)
    torch.nn.init.normal_(head.mlp[-1].weight, std=0.5)  # move away from the identity
    b, f2, p, f3 = _inputs()
    _, t = head(b, f2, p, f3)
    r = t[:3, :3]
    torch.testing.assert_close(r @ r.t(), torch.eye(3), atol=1e-5, rtol=0)
    assert float(torch.det(r.detach())) == pytest.approx(1.0, abs=1e-5)
    torch.testing.assert_close(t[3], torch.tensor([0.0, 0.0, 0.0, 1.0]))
    assert not torch.allclose(t, torch.eye(4))
    t[:3].sum().backward()
    for name, grad in [("img_feats", f2.grad), ("pcd_feats", f3.grad)]:
        assert grad is not None and grad.abs().sum() > 0, name
    assert all(p_.grad is not None for p_ in head.parameters())


def test_bearings_only_ignores_image_features():
    torch.manual_seed(0)
    head = PoseHead(8, 8, dim=16, hidden=16, neighbors=4, bearings_only=True)
    torch.nn.init.normal_(head.mlp[-1].weight, std=0.5)
    b, f2, p, f3 = _inputs()
    _, t1 = head(b, f2, p, f3)
    _, t2 = head(b, f2 * 0 + 3.0, p, f3)
    torch.testing.assert_close(t1, t2)
    assert head.encoder_2d.lift.in_features == 3


def test_pose_head_rejects_empty_and_bad_pool():
    head = PoseHead(8, 8, dim=16, hidden=16)
    b, f2, p, f3 = _inputs()
    with pytest.raises(InputError):
        head(b[:0], f2[:0], p, f3)
    with pytest.raises(InputError, match="pool"):
        PoseHead(8, 8, pool="sum")
