"""The one LightningDataModule every method uses."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import lightning as L
import numpy as np
from torch.utils.data import DataLoader, Sampler

from mincd_bench.data.batch import PairSample
from mincd_bench.data.pairs import Collate, PairDataset
from mincd_bench.data.registry import ResolvedData, resolve_data


class IntervalSampler(Sampler[int]):
    """Epoch ``e`` yields samples ``e * per_epoch`` to ``(e + 1) * per_epoch - 1`` of one endless
    stream: permutations of the ``n`` train pairs, pass ``k`` shuffled by ``(seed, k)``. An epoch is
    a stage-2 validation interval; every pair is seen once per pass whatever the interval, the
    order depends only on the seed (the same for every method) and the epoch (Lightning calls
    :meth:`set_epoch`), so a resumed training continues the same stream."""

    def __init__(self, n: int, per_epoch: int, seed: int = 0):
        if n < 1:
            raise ValueError("no train pairs to sample")
        self.n, self.per_epoch, self.seed, self.epoch = int(n), int(per_epoch), int(seed), 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.per_epoch

    def indices(self, epoch: int) -> list[int]:
        start = epoch * self.per_epoch
        out: list[int] = []
        k = start // self.n
        while len(out) < self.per_epoch:
            perm = np.random.default_rng([self.seed, k]).permutation(self.n)
            lo = start + len(out) - k * self.n
            out.extend(int(i) for i in perm[lo : lo + self.per_epoch - len(out)])
            k += 1
        return out

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices(self.epoch))


class I2PDataModule(L.LightningDataModule):
    """Image/point-cloud pairs of one prepared dataset, filtered by scene per split.

    Args:
        cfg: the full config (uses ``cfg.data`` and ``cfg.train.batch_size``).
        data: ``synthetic`` (the suite's stand-in, rendered on first use), a stand-in name
            (``synthetic-rgbdv2-like``...), or the path of a prepared dataset.
        train_scenes / val_scenes / test_scenes: scene names; ``None`` = every scene of that split;
            ``val_scenes=None`` uses the train scenes' validation pairs.
        sample_transform: the model's per-sample preprocessing, run in the collate (in workers).
        seed: seed of the train split's order and of the fixed validation point subsets.
        splits: the splits this module will load (``("train",)``: train and val; ``("test",)``);
            of a synthetic stand-in only their sequences are rendered. ``None``: every split.
        test_data: the dataset of the test split (a cross-dataset run); ``None``: ``data``.
        test_seed: seed of the fixed test point subsets; ``None``: ``seed``.
    """

    def __init__(
        self,
        cfg,
        data: str | Path = "synthetic",
        train_scenes: Sequence[str] | None = None,
        val_scenes: Sequence[str] | None = None,
        test_scenes: Sequence[str] | None = None,
        sample_transform: Callable[[PairSample], PairSample] | None = None,
        seed: int = 0,
        splits: Sequence[str] | None = None,
        test_data: str | Path | None = None,
        test_seed: int | None = None,
    ):
        super().__init__()
        self.cfg = cfg
        self.data = str(data)
        self.test_data = str(test_data) if test_data is not None else self.data
        self.test_seed = int(seed if test_seed is None else test_seed)
        self.train_scenes = list(train_scenes) if train_scenes is not None else None
        self.val_scenes = list(val_scenes) if val_scenes is not None else self.train_scenes
        self.test_scenes = list(test_scenes) if test_scenes is not None else None
        self.sample_transform = sample_transform
        self.seed = seed
        self.splits = tuple(splits) if splits is not None else None
        self._resolved: dict[str, ResolvedData] = {}
        self.datasets: dict[str, PairDataset] = {}

    def source(self, split: str) -> str:
        """The dataset ``split`` (train, val or test) is read from."""
        return self.test_data if split == "test" else self.data

    def need(self, source: str | None = None) -> dict | None:
        """What of a synthetic stand-in this module reads (split -> scenes, None = all; see
        :func:`~mincd_bench.data.render_plan.ensure_synthetic`); ``source``: of that dataset
        only."""
        if self.splits is None:
            return None
        scenes = {"train": self.train_scenes, "test": self.test_scenes}
        return {
            split: tuple(scenes[split]) if scenes[split] is not None else None
            for split in self.splits
            if source is None or self.source(split) == source
        }

    def resolved_for(self, split: str) -> ResolvedData:
        """The resolved dataset of ``split`` (rendered and prepared on first use where a
        stand-in lacks what the module's splits read)."""
        source = self.source(split)
        if source not in self._resolved:
            self._resolved[source] = resolve_data(source, create=True, need=self.need(source))
        return self._resolved[source]

    @property
    def resolved(self) -> ResolvedData:
        """The resolved dataset of the train split, or of the test split for a test-only
        module."""
        return self.resolved_for("test" if self.splits == ("test",) else "train")

    def prepare_data(self) -> None:
        for split in self.splits or ("train", "test"):
            self.resolved_for(split)

    def _pairs(self, split: str, scenes, strict: bool = True):
        """Pairs of ``split`` for ``scenes``; not ``strict``: scenes (or a split file) the dataset
        lacks are skipped instead of an error (validation is optional)."""
        from mincd_bench.data.prepared import available_scenes, load_pairs

        root = self.resolved_for(split).root
        if not strict:
            present = available_scenes(root).get(split, [])
            scenes = [s for s in (scenes if scenes is not None else present) if s in present]
            if not scenes:
                return []
        pairs = load_pairs(root, split, scenes)
        if self.inputs == "paper":  # one line saying what to rerun, before any pair is read
            from mincd_bench.data.prepared import require_point_attributes

            require_point_attributes(pairs, root, "model.inputs=paper")
        return pairs

    @property
    def inputs(self) -> str:
        """The model's inputs (``model.inputs``: matr or paper)."""
        from mincd_bench.data.inputs import inputs_of

        return inputs_of(self.cfg)

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit"):
            self.datasets["train"] = PairDataset(
                self._pairs("train", self.train_scenes),
                self.cfg.data,
                True,
                self.seed,
                inputs=self.inputs,
            )
            self.datasets["val"] = self._limited(
                "val", self.val_scenes, self.cfg.train.val_max_pairs, strict=False
            )
        if stage in (None, "test", "validate"):
            self.datasets["test"] = self._limited(
                "test", self.test_scenes, self.cfg.eval.test_max_pairs
            )

    def _limited(self, split: str, scenes, limit, strict: bool = True) -> PairDataset:
        seed = self.test_seed if split == "test" else self.seed
        pairs = self._pairs(split, scenes, strict)
        if limit:  # an even spread over the scenes: the first `limit` pairs of each scene
            by_scene: dict[str, list] = {}
            for p in pairs:
                by_scene.setdefault(p.scene, []).append(p)
            pairs = [p for v in by_scene.values() for p in v[: int(limit)]]
        return PairDataset(pairs, self.cfg.data, False, seed, inputs=self.inputs)

    def set_sample_transform(self, transform: Callable[[PairSample], PairSample] | None) -> None:
        self.sample_transform = transform

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        workers = int(self.cfg.data.num_workers)
        sampler = self.interval_sampler() if split == "train" else None
        return DataLoader(
            self.datasets[split],
            batch_size=int(self.cfg.train.batch_size),
            shuffle=shuffle if sampler is None else False,
            sampler=sampler,
            num_workers=workers,
            collate_fn=Collate(self.sample_transform),
            persistent_workers=workers > 0,
            pin_memory=False,
        )

    def interval_sampler(self) -> IntervalSampler | None:
        """Stage 2 with a step budget (``stage2.steps``,
        :func:`~mincd_bench.config.stage2_schedule`): an :class:`IntervalSampler` of
        ``val_every x batch_size`` samples per epoch; else None (a shuffled pass over the split per
        epoch)."""
        s = self.cfg.get("stage2") or {}
        if not s.get("enabled") or s.get("steps") is None:
            return None
        return IntervalSampler(
            len(self.datasets["train"]),
            int(s["val_every"]) * int(self.cfg.train.batch_size),
            self.seed,
        )

    def train_dataloader(self) -> DataLoader:
        """The epoch-seeded, resumable train loader
        (:func:`~mincd_bench.data.resumable.resumable_loader`): its order and samples depend on the
        seed and the epoch only, and a resume skips the batches done."""
        from mincd_bench.data.resumable import resumable_loader

        workers = int(self.cfg.data.num_workers)
        return resumable_loader(
            self.datasets["train"],
            self.seed,
            trainer=self.trainer,
            order=self.interval_sampler(),
            batch_size=int(self.cfg.train.batch_size),
            num_workers=workers,
            collate_fn=Collate(self.sample_transform),
            persistent_workers=workers > 0,
            pin_memory=False,
        )

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)

    def test_scene_names(self) -> list[str]:
        return sorted({p.scene for p in self.datasets["test"].pairs})

    def iter_train_clouds(self, limit: int | None = None) -> Iterator[np.ndarray]:
        """Fragment clouds ``(N, 3)`` of the train split, subsampled to ``max_points`` (for
        calibration)."""
        dataset = self.datasets.get("train") or PairDataset(
            self._pairs("train", self.train_scenes), self.cfg.data
        )
        rng = np.random.default_rng(self.seed)
        for i in range(len(dataset) if limit is None else min(limit, len(dataset))):
            points = dataset.load_cloud(i)
            if self.cfg.data.max_points and len(points) > self.cfg.data.max_points:
                points = points[rng.choice(len(points), self.cfg.data.max_points, replace=False)]
            yield points
