"""Aggregation: per pair -> per scene -> mean over scenes, and a torchmetrics wrapper.

Metric names (fractions in [0, 1] except RRE deg, RTE m, RMSE m):
IR, FMR (share of pairs with IR >= fmr_threshold), PIR, RR@X (share of pairs with RMSE < X),
RRE/RTE (mean over pairs registered at the first RR threshold), pairs.
"""

from __future__ import annotations

import hashlib
import math
from collections import defaultdict
from dataclasses import asdict

import numpy as np
import torch
from torchmetrics import Metric

from mincd_bench.metrics.registration import PairMetrics


def rr_key(threshold: float) -> str:
    return f"RR@{threshold:g}"


def scene_metrics(
    pairs: list[PairMetrics],
    fmr_threshold: float = 0.1,
    rr_thresholds: tuple[float, ...] = (0.05, 0.1),
) -> dict[str, float]:
    """Means over the pairs of one scene."""
    ir = np.array([p.ir for p in pairs], dtype=np.float64)
    rmse = np.array([p.rmse for p in pairs], dtype=np.float64)
    pir = np.array([p.pir for p in pairs], dtype=np.float64)
    out = {
        "pairs": float(len(pairs)),
        "IR": float(ir.mean()),
        "FMR": float((ir >= fmr_threshold).mean()),
        "PIR": float(np.nanmean(pir)) if np.isfinite(pir).any() else float("nan"),
    }
    for t in rr_thresholds:
        out[rr_key(t)] = float((rmse < t).mean())
    ok = rmse < rr_thresholds[0]
    out["RRE"] = (
        float(np.mean([p.rre for p, k in zip(pairs, ok, strict=False) if k]))
        if ok.any()
        else float("nan")
    )
    out["RTE"] = (
        float(np.mean([p.rte for p, k in zip(pairs, ok, strict=False) if k]))
        if ok.any()
        else float("nan")
    )
    return out


def aggregate(
    pairs: list[PairMetrics],
    fmr_threshold: float = 0.1,
    rr_thresholds: tuple[float, ...] = (0.05, 0.1),
) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """``(per_scene, mean)``: average within each scene first, then across scenes (NaNs skipped)."""
    by_scene: dict[str, list[PairMetrics]] = defaultdict(list)
    for p in pairs:
        by_scene[p.scene].append(p)
    per_scene = {
        s: scene_metrics(v, fmr_threshold, tuple(rr_thresholds))
        for s, v in sorted(by_scene.items())
    }
    mean: dict[str, float] = {}
    if per_scene:
        for key in next(iter(per_scene.values())):
            vals = [m[key] for m in per_scene.values() if not math.isnan(m[key])]
            if key == "pairs":
                mean[key] = float(sum(vals))
            else:
                mean[key] = float(np.mean(vals)) if vals else float("nan")
    return per_scene, mean


def pair_key(pair_id: str) -> int:
    """A stable 60-bit integer for a pair id (a tensor state can hold it; strings cannot sync)."""
    return int(hashlib.sha256(pair_id.encode()).hexdigest()[:15], 16)


class RegistrationMetrics(Metric):
    """torchmetrics accumulator of per-pair results; ``compute()`` -> ``(per_scene, mean)``.

    Scene names must be given up front (states are tensors so that they sync across processes;
    they live on the metric's device). Under DDP, ``compute()`` gathers every rank's pairs and
    counts each pair once, by its :func:`pair_key`: the distributed sampler pads the last share
    with repeats of the first pairs, which RANSAC (seeded per pair) scores identically.
    """

    full_state_update = False
    columns = ("scene_idx", "num_corr", "ir", "pir", "rmse", "rre", "rte")

    def __init__(
        self,
        scenes: list[str],
        fmr_threshold: float = 0.1,
        rr_thresholds: tuple[float, ...] = (0.05, 0.1),
        **kwargs,
    ):
        super().__init__(**kwargs)
        self.scenes = list(scenes)
        self.fmr_threshold = fmr_threshold
        self.rr_thresholds = tuple(rr_thresholds)
        self.add_state("pair_key", default=[], dist_reduce_fx="cat")
        for name in self.columns:
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, pair: PairMetrics) -> None:  # type: ignore[override]
        if pair.scene not in self.scenes:
            raise KeyError(f"scene {pair.scene!r} not among the metric's scenes {self.scenes}")
        values = {**asdict(pair), "scene_idx": self.scenes.index(pair.scene)}
        self.pair_key.append(
            torch.tensor([pair_key(pair.pair_id)], dtype=torch.int64, device=self.device)
        )
        for name in self.columns:
            getattr(self, name).append(
                torch.tensor([float(values[name])], dtype=torch.float64, device=self.device)
            )

    def pairs(self) -> list[PairMetrics]:
        """The pairs seen (this process's, or every rank's once synced), each once, first seen
        first; ``pair_id`` is the pair's key in hex."""

        def cat(x):
            return (
                torch.cat(x).tolist()
                if isinstance(x, list) and x
                else (x.tolist() if torch.is_tensor(x) else [])
            )

        keys = cat(self.pair_key)
        cols = [cat(getattr(self, n)) for n in self.columns]
        out, seen = [], set()
        for key, (s, n, ir, pir, rmse, rre, rte) in zip(
            keys, zip(*cols, strict=False), strict=False
        ):
            if key not in seen:
                seen.add(key)
                out.append(
                    PairMetrics(self.scenes[int(s)], f"{key:015x}", int(n), ir, pir, rmse, rre, rte)
                )
        return out

    def compute(self):  # type: ignore[override]
        return aggregate(self.pairs(), self.fmr_threshold, self.rr_thresholds)
