"""The unit-feature distance: each site's former formula, value and gradient, bit for bit;
gradcheck."""

import pytest
import torch
import torch.nn.functional as F
from torch.autograd import gradcheck

from mincd_bench.geometry.feature_distance import unit_feature_distances


def _features(seed=0):
    """Unit rows ``(6, 5)`` and ``(7, 5)``; two rows of ``y`` copy rows of ``x`` (distance ~0, where
    the clamps act)."""
    g = torch.Generator().manual_seed(seed)
    x = F.normalize(torch.randn(6, 5, generator=g, dtype=torch.float64), dim=1)
    y = F.normalize(torch.randn(7, 5, generator=g, dtype=torch.float64), dim=1)
    y[2], y[5] = x[0], x[3]
    return x, y


# the formulas the sites wrote before they shared the helper, with the arguments that keep them
OLD = {
    "matching, coarse circle loss": (
        lambda x, y: torch.sqrt((2.0 - 2.0 * x @ y.transpose(-1, -2)).clamp(min=0) + 1e-8),
        {},
    ),
    "fine circle loss, squared": (
        lambda x, y: (2.0 - 2.0 * x @ y.t()).clamp(min=0),
        {"squared": True},
    ),
    "fine circle loss, L2": (
        lambda x, y: torch.sqrt((2.0 - 2.0 * x @ y.t()).clamp(min=0) + 1e-8),
        {"squared": False},
    ),
    "bpnp": (
        lambda x, y: (2.0 - 2.0 * x @ y.t()).clamp_min(1e-12).sqrt(),
        {"eps": 0.0, "floor": 1e-12},
    ),
}


@pytest.mark.parametrize("site", OLD)
def test_equals_each_sites_former_formula_with_its_gradient(site):
    old, kwargs = OLD[site]
    x, y = _features()
    target = torch.randn(6, 7, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    results = []
    for fn in (old, lambda a, b: unit_feature_distances(a, b, **kwargs)):
        a, b = x.clone().requires_grad_(), y.clone().requires_grad_()
        d = fn(a, b)
        results.append((d.detach(), *torch.autograd.grad((d * target).sum(), (a, b))))
    for before, after in zip(*results, strict=False):
        assert torch.equal(before, after)


def test_values_at_known_angles():
    x = torch.tensor([[1.0, 0.0], [0.0, 1.0]], dtype=torch.float64)
    y = torch.tensor([[1.0, 0.0], [-1.0, 0.0]], dtype=torch.float64)
    sq = unit_feature_distances(x, y, squared=True)
    assert sq.tolist() == [[0.0, 4.0], [2.0, 2.0]]
    torch.testing.assert_close(unit_feature_distances(x, y), torch.sqrt(sq + 1e-8), rtol=0, atol=0)
    floored = unit_feature_distances(x, y, eps=0.0, floor=1e-12)
    assert floored[0, 0] == 1e-6 and floored[0, 1] == 2.0
    assert unit_feature_distances(x[None], y[None]).shape == (1, 2, 2)  # batched


@pytest.mark.parametrize("kwargs", [{}, {"squared": True}, {"eps": 0.0, "floor": 1e-12}])
def test_gradcheck(kwargs):
    g = torch.Generator().manual_seed(2)
    x = F.normalize(torch.randn(4, 3, generator=g, dtype=torch.float64), dim=1).requires_grad_()
    y = F.normalize(torch.randn(5, 3, generator=g, dtype=torch.float64), dim=1).requires_grad_()
    assert gradcheck(lambda a, b: unit_feature_distances(a, b, **kwargs), (x, y))
