"""The zero attached to the graph: the value of a loss term that has nothing to add.

A term that is skipped (no correspondence, no keypoint, a pose that did not converge) still returns
a tensor on the graph of the inputs it would have used, so that the total loss always backpropagates
(a zero gradient to each) and is never a plain Python 0 or a leaf without ``grad_fn``.
"""

from __future__ import annotations

from torch import Tensor


def attached_zero(first: Tensor, *more: Tensor, dim: int | None = None) -> Tensor:
    """``t.sum() * 0`` (``dim`` given: ``t.sum(dim) * 0``) of each tensor, added up in order.

    Exactly 0 for finite inputs, with a zero gradient to every tensor.
    """
    total = _zero(first, dim)
    for t in more:
        total = total + _zero(t, dim)
    return total


def _zero(t: Tensor, dim: int | None) -> Tensor:
    return (t.sum() if dim is None else t.sum(dim)) * 0
