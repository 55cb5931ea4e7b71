"""A method's own per-pair test metrics (e.g. MinCD-Net's keypoint precision), aggregated like the
protocol's.

``compute()`` -> ``(per_scene, mean)``: the mean over the pairs of each scene, then the mean over
scenes; NaN values (undefined for a pair, e.g. a precision with nothing predicted) are skipped at
both levels, and a scene with only NaN gets NaN. A torchmetrics ``Metric`` like
:class:`~mincd_bench.metrics.protocol.RegistrationMetrics`: under DDP ``compute()`` gathers every
rank's pairs and counts each pair once (its pair key). Every pair must give the same metric names.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import torch
from torchmetrics import Metric

from mincd_bench.metrics.protocol import pair_key


class ExtraPairMetrics(Metric):
    """Accumulates ``update(scene, {name: value}, pair_id)`` per pair of the given ``scenes``."""

    full_state_update = False

    def __init__(self, scenes: list[str], **kwargs) -> None:
        super().__init__(**kwargs)
        self.scenes = list(scenes)
        self.names: list[str] | None = None
        for name in ("pair_key", "scene_idx", "values"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, scene: str, values: dict[str, float], pair_id: str) -> None:  # type: ignore[override]
        if scene not in self.scenes:
            raise KeyError(f"scene {scene!r} not among the metric's scenes {self.scenes}")
        if self.names is None:
            self.names = sorted(values)
        if sorted(values) != self.names:
            raise KeyError(
                f"pair {pair_id!r} gives metrics {sorted(values)}, the others {self.names}"
            )
        self.pair_key.append(
            torch.tensor([pair_key(pair_id)], dtype=torch.int64, device=self.device)
        )
        self.scene_idx.append(
            torch.tensor([self.scenes.index(scene)], dtype=torch.int64, device=self.device)
        )
        self.values.append(
            torch.tensor(
                [[float(values[k]) for k in self.names]], dtype=torch.float64, device=self.device
            )
        )

    def __len__(self) -> int:
        """Pairs updated in this process (repeats included)."""
        return len(self.pair_key) if isinstance(self.pair_key, list) else int(self.pair_key.numel())

    def compute(self) -> tuple[dict[str, dict[str, float]], dict[str, float]]:  # type: ignore[override]
        def cat(x):
            return torch.cat(x) if isinstance(x, list) and x else x if torch.is_tensor(x) else None

        keys, scenes, values = cat(self.pair_key), cat(self.scene_idx), cat(self.values)
        if keys is None or not self.names:
            return {}, {}
        by_scene: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        seen = set()
        for key, s, row in zip(
            keys.tolist(), scenes.tolist(), values.reshape(len(keys), -1).tolist(), strict=False
        ):
            if key in seen:
                continue
            seen.add(key)
            for name, v in zip(self.names, row, strict=False):
                by_scene[self.scenes[int(s)]][name].append(v)

        def nanmean(vals):
            vals = [v for v in vals if not math.isnan(v)]
            return float(np.mean(vals)) if vals else float("nan")

        per_scene = {s: {k: nanmean(v) for k, v in d.items()} for s, d in sorted(by_scene.items())}
        mean = {k: nanmean([d[k] for d in per_scene.values() if k in d]) for k in self.names}
        return per_scene, mean
