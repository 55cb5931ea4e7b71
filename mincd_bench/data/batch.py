"""Typed containers for one image/fragment pair and for a collated batch."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch


@dataclass
class PairSample:
    """One image/point-cloud pair as the DataModule hands it to the collate function.

    Attributes:
        image: ``(1, H, W)`` float32, grey in [0, 1] minus its mean (MATR input).
        image_u8: ``(H, W)`` uint8 grey image (for keypoint detectors).
        depth: ``(H, W)`` float32 metres, 0 = invalid, at the image resolution.
        points: ``(N, 3)`` float32 fragment points in the cloud frame (augmented when training).
        feats: ``(N, 1)`` float32 point features (ones).
        intrinsics: ``(3, 3)`` float32 intrinsics at the image resolution.
        cloud_to_camera: ``(4, 4)`` float32 ground truth (updated by augmentation).
        corr_pixels: ``(M, 2)`` int64 GT pixels ``(u, v)``.
        corr_indices: ``(M,)`` int64 GT point indices into ``points``.
        scene: scene name; ``dataset``: dataset name; ``pair_id``: unique id in its dataset.
        overlap: the pair's overlap as prepared.
        extras: per-sample model preprocessing (e.g. the KPConv neighbour pyramid), keyed by name.
    """

    image: torch.Tensor
    image_u8: torch.Tensor
    depth: torch.Tensor
    points: torch.Tensor
    feats: torch.Tensor
    intrinsics: torch.Tensor
    cloud_to_camera: torch.Tensor
    corr_pixels: torch.Tensor
    corr_indices: torch.Tensor
    scene: str
    dataset: str
    pair_id: str
    overlap: float
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class Batch:
    """A collated batch of ``B`` pairs. Images are stacked; clouds stay per sample (variable N).

    Attributes:
        image: ``(B, 1, H, W)``; image_u8 ``(B, H, W)``; depth ``(B, H, W)``.
        intrinsics: ``(B, 3, 3)``; cloud_to_camera ``(B, 4, 4)``.
        points, feats, corr_pixels, corr_indices: lists of length B (shapes as in PairSample).
        extras: lists of length B per key (whatever the model's preprocess put there).
    """

    image: torch.Tensor
    image_u8: torch.Tensor
    depth: torch.Tensor
    intrinsics: torch.Tensor
    cloud_to_camera: torch.Tensor
    points: list[torch.Tensor]
    feats: list[torch.Tensor]
    corr_pixels: list[torch.Tensor]
    corr_indices: list[torch.Tensor]
    scene: list[str]
    dataset: list[str]
    pair_id: list[str]
    overlap: list[float]
    extras: dict[str, list[Any]] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.points)


def collate(samples: list[PairSample]) -> Batch:
    """Stacks images, keeps clouds as lists; extras become per-key lists."""
    keys = samples[0].extras.keys()
    return Batch(
        image=torch.stack([s.image for s in samples]),
        image_u8=torch.stack([s.image_u8 for s in samples]),
        depth=torch.stack([s.depth for s in samples]),
        intrinsics=torch.stack([s.intrinsics for s in samples]),
        cloud_to_camera=torch.stack([s.cloud_to_camera for s in samples]),
        points=[s.points for s in samples],
        feats=[s.feats for s in samples],
        corr_pixels=[s.corr_pixels for s in samples],
        corr_indices=[s.corr_indices for s in samples],
        scene=[s.scene for s in samples],
        dataset=[s.dataset for s in samples],
        pair_id=[s.pair_id for s in samples],
        overlap=[s.overlap for s in samples],
        extras={k: [s.extras[k] for s in samples] for k in keys},
    )
