"""The train loader a resumed training continues exactly
(:mod:`mincd_bench.bench.running.checkpoints`).

The train order of epoch ``e`` is a permutation seeded by ``(seed, e)`` (or an epoch-only order
such as stage 2's interval sampler) and each sample's randomness is drawn from
``rng [seed, e, index]`` (:class:`EpochSeeded`): neither depends on the process's history, the
number of loader workers or an earlier interruption. Lightning keeps the loader's state (epoch,
batches done) in the checkpoint and hands it back on resume; the sampler then skips the batches of
that epoch already trained.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler


class EpochSeeded(Dataset):
    """A train :class:`~mincd_bench.data.pairs.PairDataset` read by ``(epoch, index)`` keys: the
    sample's point subset and augmentation come from ``rng [seed, epoch, index]``."""

    def __init__(self, pairs, seed: int):
        self.pairs = pairs
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, key):
        epoch, index = key
        return self.pairs.sample(
            int(index), np.random.default_rng([self.seed, int(epoch), int(index), 7919])
        )


class ResumableSampler(DistributedSampler):
    """The epoch's order (``set_epoch`` by Lightning): a permutation seeded by ``(seed, epoch)``, or
    ``order``'s indices for that epoch (a sampler with ``set_epoch`` whose order depends on the
    epoch only, e.g. stage 2's interval sampler); this rank's share of it under DDP, as
    ``(epoch, index)`` keys. :meth:`resume` skips the first samples, once."""

    def __init__(self, dataset, seed: int, num_replicas: int = 1, rank: int = 0, order=None):
        super().__init__(
            dataset,
            num_replicas=num_replicas,
            rank=rank,
            shuffle=True,
            seed=int(seed),
            drop_last=False,
        )
        self.order = order
        if order is not None:
            self.num_samples = -(-len(order) // self.num_replicas)
            self.total_size = self.num_samples * self.num_replicas
        self.skip = 0

    def resume(self, epoch: int, skip: int) -> None:
        self.set_epoch(int(epoch))
        self.skip = int(skip)

    def _indices(self) -> list[int]:
        if self.order is None:
            return list(super().__iter__())
        self.order.set_epoch(self.epoch)
        indices = [int(i) for i in self.order]
        indices += indices[
            : self.total_size - len(indices)
        ]  # DDP: pad to an even share, as DistributedSampler
        return indices[self.rank : self.total_size : self.num_replicas]

    def __iter__(self):
        epoch, skip = self.epoch, self.skip
        self.skip = 0
        return iter([(epoch, i) for i in self._indices()[skip:]])


class ResumableLoader(DataLoader):
    """A DataLoader whose state (the epoch, the batches of it trained) Lightning keeps in the
    checkpoint (``trainer``: set by the datamodule, read at save time)."""

    trainer = None

    def state_dict(self) -> dict[str, int]:
        t = self.trainer
        if t is None:
            return {"epoch": 0, "batches": 0}
        epoch, done = (
            int(t.current_epoch),
            int(t.fit_loop.epoch_loop.batch_progress.current.processed),
        )
        if done >= t.num_training_batches:  # saved at the epoch's end: the next one starts afresh
            epoch, done = epoch + 1, 0
        return {"epoch": epoch, "batches": done}

    def load_state_dict(self, state_dict: dict[str, int]) -> None:
        self.sampler.resume(
            int(state_dict["epoch"]), int(state_dict["batches"]) * int(self.batch_size)
        )


def resumable_loader(pairs, seed: int, trainer=None, order=None, **kwargs) -> ResumableLoader:
    """The train loader of ``pairs`` (a train PairDataset) for ``seed`` (``order``: see
    :class:`ResumableSampler`): its own generator, so creating an iterator never draws from the
    global RNG the model's steps use."""
    world, rank = 1, 0
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        world, rank = torch.distributed.get_world_size(), torch.distributed.get_rank()
    dataset = EpochSeeded(pairs, seed)
    loader = ResumableLoader(
        dataset,
        sampler=ResumableSampler(dataset, seed, world, rank, order),
        generator=torch.Generator().manual_seed(int(seed) % 2**63),
        **kwargs,
    )
    loader.trainer = trainer
    return loader
