"""Entropy-regularised optimal transport (Sinkhorn) in the log domain, differentiable by autograd.

Solves ``max_P <P, S> / temperature + H(P)`` subject to ``P 1 = mu`` and ``P^T 1 = nu`` with
alternating log-sum-exp updates of the dual potentials (Cuturi 2013; log-domain form as in
SuperGlue). Two ways to handle sets of different or variable size:

- **padding masks** (``row_mask`` / ``col_mask``): padded rows / columns get zero marginal and
  come out with plan entries exactly 0 (log plan ``-inf``) — BPnPNet's "zero prior probability"
  for replicated points;
- **dustbin** (``dustbin=alpha``): an extra row and column with score ``alpha`` (a float or a
  learnable scalar tensor) absorb unmatched mass; the default marginals are then SuperGlue's
  ``mu = [1, ..., 1, n] / (m + n)`` and ``nu = [1, ..., 1, m] / (m + n)`` over valid entries.

Without a dustbin the default marginals are uniform over the valid rows / columns (each sums to 1).
Gradients flow to ``scores``, ``dustbin`` and explicit marginals through the unrolled iterations.

**Backward** (``backward``; the gradient is always that of the same unrolled iterations, not an
implicit fixed-point gradient):

- ``autograd``: plain autograd through the iterations keeps two ``(M, N)`` intermediates per
  iteration (100 iterations at M = N = 1000 in float32: ~1 GiB per sample);
- ``checkpoint``: each iteration runs under :func:`torch.utils.checkpoint.checkpoint`: only the
  potentials ``f, g`` (vectors) are kept per iteration and one iteration's graph is rebuilt at a
  time in the backward, ``O(iterations (M + N) + M N)`` memory for one extra forward pass, and
  checkpoint's per-iteration bookkeeping (~4x the plain time at M = N = 60, 2x at 1000);
- ``fused``: the iterations run without a graph, keeping the potentials only, and a hand-written
  backward replays them in reverse, each log-sum-exp's derivative (a softmax) recomputed from the
  stored potentials: checkpoint's memory, no graph bookkeeping, faster than plain autograd. The
  gradient equals the plain one up to rounding (tests/geometry/test_sinkhorn.py).
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable
from torch.utils.checkpoint import checkpoint as _checkpoint

from mincd_bench.errors import InputError

_WHERE = "geometry.sinkhorn.log_sinkhorn"
BACKWARDS = ("autograd", "checkpoint", "fused")


def log_sinkhorn(
    scores: torch.Tensor,
    row_marginals: torch.Tensor | None = None,
    col_marginals: torch.Tensor | None = None,
    *,
    iterations: int = 100,
    temperature: float = 1.0,
    dustbin: float | torch.Tensor | None = None,
    row_mask: torch.Tensor | None = None,
    col_mask: torch.Tensor | None = None,
    checkpoint: bool = False,
    backward: str | None = None,
) -> torch.Tensor:
    """Log transport plan for ``scores (B, M, N)`` (higher = more similar).

    Args:
        scores: similarity matrix; for a cost / distance matrix ``D`` pass ``-D``.
        row_marginals: ``(B, M)`` (``(B, M + 1)`` with a dustbin) non-negative masses; default
            above.
        col_marginals: ``(B, N)`` (``(B, N + 1)`` with a dustbin); both must have the same total.
        iterations: number of (row, column) update pairs (fixed, so the graph is deterministic).
        temperature: entropic regularisation ``epsilon``; the kernel is ``exp(scores / epsilon)``
            (BPnPNet: ``epsilon = 1 / lambda = 0.1`` on distances).
        dustbin: score of the dustbin row and column, or None for no dustbin.
        row_mask, col_mask: ``(B, M)`` / ``(B, N)`` bool, True = valid; padded entries get plan 0.
        checkpoint: shorthand for ``backward="checkpoint"`` (when ``backward`` is None).
        backward: ``autograd`` | ``checkpoint`` | ``fused`` (module docstring); default
            ``autograd``, or ``checkpoint`` with ``checkpoint=True``.

    Returns:
        ``log P`` of shape ``(B, M, N)`` or ``(B, M + 1, N + 1)`` with a dustbin (last row /
        column); masked rows / columns are ``-inf``. ``P = log_P.exp()`` has the requested marginals
        (up to the convergence reached in ``iterations``).
    """
    if scores.ndim != 3:
        raise InputError(_WHERE, f"scores must be (B, M, N), got shape {tuple(scores.shape)}")
    if not torch.isfinite(scores).all():
        raise InputError(_WHERE, "scores contain NaN or inf")
    if temperature <= 0:
        raise InputError(_WHERE, f"temperature must be > 0, got {temperature}")
    if iterations < 1:
        raise InputError(_WHERE, f"iterations must be >= 1, got {iterations}")
    backward = backward or ("checkpoint" if checkpoint else "autograd")
    if backward not in BACKWARDS:
        raise InputError(
            _WHERE, f"backward must be one of {', '.join(BACKWARDS)}, got {backward!r}"
        )
    b, m, n = scores.shape
    row_mask = _mask(row_mask, (b, m), scores, "row_mask")
    col_mask = _mask(col_mask, (b, n), scores, "col_mask")

    kernel = scores / temperature
    if dustbin is not None:
        alpha = torch.as_tensor(dustbin, dtype=scores.dtype, device=scores.device) / temperature
        if alpha.numel() != 1 or not torch.isfinite(alpha).all():
            raise InputError(_WHERE, "dustbin must be one finite scalar score")
        kernel = torch.cat([kernel, alpha.reshape(1, 1, 1).expand(b, m, 1)], dim=2)
        kernel = torch.cat([kernel, alpha.reshape(1, 1, 1).expand(b, 1, n + 1)], dim=1)
        ones = torch.ones(b, 1, dtype=torch.bool, device=scores.device)
        row_mask = torch.cat([row_mask, ones], dim=1)
        col_mask = torch.cat([col_mask, ones], dim=1)
    rows, cols = kernel.shape[1], kernel.shape[2]

    mu = _marginals(
        row_marginals, row_mask, col_mask, rows, dustbin is not None, "row_marginals", scores.dtype
    )
    nu = _marginals(
        col_marginals, col_mask, row_mask, cols, dustbin is not None, "col_marginals", scores.dtype
    )
    total_mu, total_nu = mu.sum(1), nu.sum(1)
    if ((total_mu - total_nu).abs() > 1e-6 * torch.maximum(total_mu, total_nu)).any():
        raise InputError(
            _WHERE, "row_marginals and col_marginals must have the same total per batch item"
        )
    # zero mass acts like a mask; masked entries get a large negative finite log-kernel, which
    # keeps every logsumexp and its gradient finite, and are set to -inf at the end
    row_mask = row_mask & (mu > 0)
    col_mask = col_mask & (nu > 0)
    valid = row_mask[:, :, None] & col_mask[:, None, :]
    neg = torch.finfo(scores.dtype).min / 4
    kernel = torch.where(valid, kernel, torch.full_like(kernel, neg))
    log_mu = torch.where(
        row_mask, mu.clamp_min(torch.finfo(mu.dtype).tiny).log(), torch.full_like(mu, neg)
    )
    log_nu = torch.where(
        col_mask, nu.clamp_min(torch.finfo(nu.dtype).tiny).log(), torch.full_like(nu, neg)
    )

    f = torch.zeros_like(log_mu)
    g = torch.zeros_like(log_nu)
    if backward == "fused" and torch.is_grad_enabled():
        f, g = _FusedIterations.apply(kernel, log_mu, log_nu, iterations)
    elif backward == "checkpoint" and torch.is_grad_enabled():
        for _ in range(iterations):
            f, g = _checkpoint(_iteration, kernel, log_mu, log_nu, g, use_reentrant=False)
    else:
        for _ in range(iterations):
            f, g = _iteration(kernel, log_mu, log_nu, g)
    log_plan = kernel + f[:, :, None] + g[:, None, :]
    return torch.where(valid, log_plan, torch.full_like(log_plan, float("-inf")))


def _iteration(
    kernel: torch.Tensor, log_mu: torch.Tensor, log_nu: torch.Tensor, g: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One (row, column) update pair of the dual potentials: ``g -> (f, g')``."""
    f = log_mu - torch.logsumexp(kernel + g[:, None, :], dim=2)
    return f, log_nu - torch.logsumexp(kernel + f[:, :, None], dim=1)


class _FusedIterations(torch.autograd.Function):
    """``(kernel, log_mu, log_nu, iterations) -> (f, g)``: the iterations of :func:`_iteration` from
    ``g = 0`` without a graph; the backward replays them in reverse from the stored potentials."""

    @staticmethod
    def forward(ctx, kernel, log_mu, log_nu, iterations):
        g = torch.zeros_like(log_nu)
        fs, gs = [], []
        for _ in range(iterations):
            gs.append(g)  # the g each f is computed from
            f, g = _iteration(kernel, log_mu, log_nu, g)
            fs.append(f)
        ctx.save_for_backward(kernel, torch.stack(fs), torch.stack(gs))
        return f, g

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_f, grad_g):
        kernel, fs, gs = ctx.saved_tensors
        grad_k = torch.zeros_like(kernel)
        grad_mu = torch.zeros_like(fs[0])
        grad_nu = torch.zeros_like(gs[0])
        df = torch.zeros_like(fs[0]) if grad_f is None else grad_f
        dg = torch.zeros_like(gs[0]) if grad_g is None else grad_g
        for t in range(fs.shape[0] - 1, -1, -1):
            # g_t = log_nu - logsumexp_rows(kernel + f_t): d/d(kernel + f_t) = -softmax over rows
            grad_nu += dg
            w = torch.softmax(kernel + fs[t][:, :, None], dim=1) * dg[:, None, :]
            grad_k -= w
            df = df - w.sum(2)
            # f_t = log_mu - logsumexp_cols(kernel + g_{t-1})
            grad_mu += df
            w = torch.softmax(kernel + gs[t][:, None, :], dim=2) * df[:, :, None]
            grad_k -= w
            dg = -w.sum(1)
            df = torch.zeros_like(df)  # f_{t-1} feeds g_{t-1} only
        return grad_k, grad_mu, grad_nu, None


def sinkhorn(scores: torch.Tensor, *args, **kwargs) -> torch.Tensor:
    """Transport plan ``P = exp(log_sinkhorn(...))``; same arguments as :func:`log_sinkhorn`."""
    return log_sinkhorn(scores, *args, **kwargs).exp()


def _mask(mask, shape, like, name):
    if mask is None:
        return torch.ones(shape, dtype=torch.bool, device=like.device)
    if tuple(mask.shape) != shape:
        raise InputError(_WHERE, f"{name} must have shape {shape}, got {tuple(mask.shape)}")
    return mask.to(torch.bool)


def _marginals(marginals, own_mask, other_mask, size, has_dustbin, name, dtype):
    b = own_mask.shape[0]
    if marginals is not None:
        if tuple(marginals.shape) != (b, size):
            raise InputError(
                _WHERE, f"{name} must have shape {(b, size)}, got {tuple(marginals.shape)}"
            )
        if not torch.isfinite(marginals).all() or (marginals < 0).any():
            raise InputError(_WHERE, f"{name} must be finite and non-negative")
        return marginals.to(dtype) * own_mask
    own = own_mask.to(dtype)
    if has_dustbin:
        real = own[:, :-1]
        n_own = real.sum(1, keepdim=True)
        n_other = other_mask[:, :-1].to(dtype).sum(1, keepdim=True)
        return torch.cat([real, n_other], dim=1) / (n_own + n_other).clamp_min(1)
    return own / own.sum(1, keepdim=True).clamp_min(1)
