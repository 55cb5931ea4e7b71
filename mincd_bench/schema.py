"""The config schema: every key a run reads, its type, and what the loader checks beside the type.

One frozen dataclass per config section (:class:`Profile` is the whole config); a field's
annotation is its key's type (``X | None``: null is a value of it), and :func:`key` adds its range,
whether an empty list is refused, the value runs used before the key existed (``since``: such a key
stays out of a run's identity at that value, and a config saved without it gets it) and whether it
names a run at all (``identity``). The values are the profiles' (``experiments/profiles/*.yaml``):
``paper.yaml`` holds every key at the paper's value, the other profiles change some.
"""

import types
from dataclasses import dataclass, field, fields, is_dataclass
from functools import cache
from typing import Any, Union, get_args, get_origin, get_type_hints

# (low, high, low inclusive, high inclusive) of a numeric key; a list is checked element-wise
POSITIVE_INT, COUNT = (1, None, True, True), (0, None, True, True)
POSITIVE, NONNEGATIVE = (0.0, None, False, True), (0.0, None, True, True)
SHARE, UNIT, OPEN_UNIT = (0.0, 1.0, True, True), (0.0, 1.0, False, True), (0.0, 1.0, True, False)
PNP_POINTS = (4, None, True, True)  # a PnP needs 4 correspondences
# OpenCV takes RANSAC's iteration count and its RNG seed as a C int; a larger value is an
# overload error there, not a pose.
INT32_MAX = 2**31 - 1
RANSAC_ITERATIONS, RANSAC_SEED = (1, INT32_MAX, True, True), (0, INT32_MAX, True, True)

ALWAYS = object()  # ``since`` of a key every run had


@dataclass(frozen=True)
class Key:
    """One key of the schema: its type annotation and what :func:`key` declared."""

    kind: Any
    bounds: tuple | None = None
    nonempty: bool = False
    since: Any = ALWAYS
    identity: bool = True

    @property
    def nullable(self) -> bool:
        return type(None) in get_args(self.kind)

    @property
    def base(self) -> Any:
        """The type without its ``| None``."""
        if get_origin(self.kind) in (Union, types.UnionType):
            rest = [a for a in get_args(self.kind) if a is not type(None)]
            return rest[0]
        return self.kind


def key(
    bounds: tuple | None = None,
    *,
    nonempty: bool = False,
    since: Any = ALWAYS,
    identity: bool = True,
):
    """A schema field with its range and history (see :class:`Key`)."""
    return field(
        metadata={"bounds": bounds, "nonempty": nonempty, "since": since, "identity": identity}
    )


@dataclass(frozen=True)
class DataAugment:
    rotation: float = key(NONNEGATIVE)
    translation_std: float = key(NONNEGATIVE)
    jitter: float = key(NONNEGATIVE)


@dataclass(frozen=True)
class Data:
    image_size: list[int]
    max_points: int = key(POSITIVE_INT)
    matching_radius_3d: float = key(POSITIVE)
    matching_radius_2d: float = key(POSITIVE)
    max_depth: float = key(POSITIVE, since=6.0)
    image_normals: str | None = key(since=None)
    augment: DataAugment
    num_workers: int = key(COUNT)


@dataclass(frozen=True)
class Train:
    epochs: int = key(POSITIVE_INT)
    batch_size: int = key(POSITIVE_INT)
    lr: float = key(POSITIVE)
    trunk_lr: float | None = key(POSITIVE, since=None)
    weight_decay: float = key(NONNEGATIVE)
    lr_gamma: float = key(UNIT)
    max_steps_per_epoch: int | None = key(POSITIVE_INT)
    val_max_pairs: int | None
    grad_clip: float | None
    init: str
    checkpoint_every_steps: int = key(POSITIVE_INT, since=None, identity=False)


@dataclass(frozen=True)
class Pretrain:
    data: str
    epoch_steps: int = key(POSITIVE_INT)
    lr_gamma: float = key(UNIT)
    lr: float | None = key(POSITIVE, since=None)
    val_pairs_per_room: int = key(POSITIVE_INT)
    rooms: str | None = key(since=None)


@dataclass(frozen=True)
class Stage2:
    enabled: bool
    steps: int | None = key(POSITIVE_INT)
    val_every: int | None = key(POSITIVE_INT)
    lr: float | None = key(POSITIVE)
    own_lr: float | None = key(POSITIVE)
    lr_gamma: float | None = key(UNIT)


@dataclass(frozen=True)
class Eval:
    ir_threshold: float = key(POSITIVE)
    pir_acceptance_overlap: float = key(SHARE)
    fmr_threshold: float = key(NONNEGATIVE)
    rr_thresholds: list[float] = key(POSITIVE, nonempty=True)
    ransac_iterations: int = key(RANSAC_ITERATIONS)
    ransac_reprojection_px: float = key(POSITIVE)
    ransac_seed: int = key(RANSAC_SEED)
    test_max_pairs: int | None


@dataclass(frozen=True)
class ModelImage:
    in_channels: int
    base_channels: int
    coarse_channels: int
    fine_channels: int


@dataclass(frozen=True)
class ModelPoint:
    in_channels: int
    num_stages: int
    voxel_size: float = key(POSITIVE)
    kernel_size: int
    kpconv_radius: float
    kpconv_sigma: float
    init_channels: int
    coarse_channels: int
    fine_channels: int
    neighbor_percentile: float = key(UNIT)
    leaky_slope: float
    upsampling: str
    kernel_jitter: bool
    kpconv_normalization: str


@dataclass(frozen=True)
class ModelTransformer:
    hidden_dim: int
    num_heads: int
    blocks: list[str]
    image_tokens: list[int]
    output_dim: int
    fourier_length: int
    dropout: float = key(OPEN_UNIT, since=0.0)


@dataclass(frozen=True)
class ModelMatching:
    patch_scales: list[list[int]]
    max_patch_points: int = key(POSITIVE_INT)
    coarse_topk: int = key(POSITIVE_INT)
    coarse_threshold: float
    coarse_min_pairs: int = key(COUNT)
    fine_topk: int = key(POSITIVE_INT)
    fine_threshold: float = key(SHARE)
    patch_pixel_stride: int = key(POSITIVE_INT)
    min_patch_points: int = key(COUNT)
    mask_image_patches_by_depth: bool


@dataclass(frozen=True)
class Model:
    inputs: str | None = key(since=None)
    image: ModelImage
    point: ModelPoint
    transformer: ModelTransformer
    fine_centering: bool
    matching: ModelMatching


@dataclass(frozen=True)
class LossCoarse:
    positive_margin: float
    negative_margin: float
    positive_optimal: float
    negative_optimal: float
    log_scale: int
    positive_overlap: float
    negative_overlap: float
    weight: float


@dataclass(frozen=True)
class LossFine:
    positive_margin: float
    negative_margin: float
    positive_optimal: float
    negative_optimal: float
    log_scale: int
    max_correspondences: int = key(POSITIVE_INT)
    positive_radius_3d: float = key(POSITIVE)
    positive_radius_2d: float = key(POSITIVE)
    negative_radius_3d: float = key(POSITIVE)
    negative_radius_2d: float = key(POSITIVE)
    weight: float
    squared_distance: bool


@dataclass(frozen=True)
class Loss:
    coarse: LossCoarse
    fine: LossFine
    official_negative_mask: bool


@dataclass(frozen=True)
class Oracle:
    noise_px: float = key(NONNEGATIVE)
    outliers: float = key(SHARE)


@dataclass(frozen=True)
class Diffpnp:
    loss: str
    epro_samples: int = key(POSITIVE_INT)
    epro_proposal_scale: float
    alpha: float
    pose_form: str
    start_epoch: int = key(COUNT)
    min_correspondences: int = key(PNP_POINTS)
    max_correspondences: int | None
    huber: float | None
    max_iterations: int = key(POSITIVE_INT)
    max_error: float | None


@dataclass(frozen=True)
class MincdPoseHead:
    dim: int
    hidden: int
    neighbors: int = key(POSITIVE_INT)
    pool: str
    bearings_only: bool


@dataclass(frozen=True)
class Mincd:
    score_threshold: float = key(UNIT)
    keypoint_share: float | None = key(UNIT, since=None)
    lambda_key: float = key(NONNEGATIVE)
    lambda_chamfer: float = key(NONNEGATIVE)
    epochs_factor: float = key(POSITIVE)
    warmup_share: float = key(OPEN_UNIT)
    visibility_tolerance: float = key(NONNEGATIVE)
    tau_px2: float = key(POSITIVE)
    metric_radius_px: float = key(POSITIVE)
    detector: str
    num_keypoints: int = key(POSITIVE_INT)
    quality_level: float
    min_distance_px: float | None = key(POSITIVE)
    fast_threshold: int
    superpoint_weights: str | None
    superpoint_threshold: float
    max_keypoints_3d: int | None = key(POSITIVE_INT)
    min_depth: float = key(NONNEGATIVE)
    test_pose: str
    pose_head: MincdPoseHead
    official_score_thresholds: bool
    official_weights: bool
    official_chamfer: bool
    chamfer_reduction: str
    official_key_loss: bool
    official_key_disks_px: list[float] = key(NONNEGATIVE)


@dataclass(frozen=True)
class Bpnp:
    keypoints: str
    max_keypoints: int = key(POSITIVE_INT)
    min_keypoints: int = key(PNP_POINTS)
    feature_head: str
    head_width: int
    head_depth: int
    temperature: float = key(POSITIVE)
    sinkhorn_iterations: int = key(POSITIVE_INT)
    sinkhorn_backward: str
    correspondence_weight: float
    gamma: float
    warmup_share: float = key(OPEN_UNIT)
    max_rotation: float
    max_translation: float
    ransac_topk: int | None
    ransac_threshold: float = key(POSITIVE)
    ransac_iterations: int = key(RANSAC_ITERATIONS)
    ransac_seed: int = key(RANSAC_SEED)
    max_iterations: int = key(POSITIVE_INT)
    max_jacobian_norm: float | None = key(POSITIVE)


@dataclass(frozen=True)
class Trainer:
    accelerator: str
    devices: str
    num_nodes: int = key(POSITIVE_INT)
    strategy: str
    precision: str
    loggers: list[str]


@dataclass(frozen=True)
class Profile:
    data: Data
    train: Train
    pretrain: Pretrain
    stage2: Stage2
    eval: Eval
    model: Model
    loss: Loss
    oracle: Oracle
    diffpnp: Diffpnp
    mincd: Mincd
    bpnp: Bpnp
    trainer: Trainer


@cache
def keys(section: type = Profile, prefix: str = "") -> dict[str, Key]:
    """Dotted key -> :class:`Key`, every key of ``section`` (sections included, their kind the
    section's dataclass)."""
    out: dict[str, Key] = {}
    hints = get_type_hints(section)
    for f in fields(section):
        dotted = f"{prefix}{f.name}"
        out[dotted] = Key(hints[f.name], **f.metadata)
        if is_dataclass(hints[f.name]):
            out.update(keys(hints[f.name], f"{dotted}."))
    return out


def leaves() -> dict[str, Key]:
    """The keys that hold values (no sections)."""
    return {k: v for k, v in keys().items() if not is_dataclass(v.kind)}
