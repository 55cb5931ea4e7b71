"""Profiles (``smoke`` | ``cpu`` | ``paper``) and YAML loading with dotted overrides.

A profile is a YAML file under ``experiments/profiles/``; ``base: NAME`` inherits another
profile and deep-merges on top of it. ``paper`` holds the paper's values; every deviation in
``cpu``/``smoke`` is a size or schedule change of the same code, never a different algorithm.
Every key a run reads is in ``paper.yaml`` (code reads the config directly, no defaults of its
own). Pixel radii and thresholds are stated at the paper's 640-wide scale and derived for
``data.image_size`` at load (:mod:`mincd_bench.pixel_scale`); a ``--set`` value is the value in use.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from mincd_bench.errors import InputError
from mincd_bench.pixel_scale import PIXEL_KEYS, SET_NOTE, scale_pixels

ROOT = Path(__file__).resolve().parent.parent
PROFILE_DIR = ROOT / "experiments" / "profiles"
PROFILES = ("smoke", "cpu", "paper")

# Keys the profiles gained after runs were recorded (until then defaults in code), at the value
# every earlier run used. At that value a key stays out of the run identity (:func:`identity`),
# so those runs keep their ids; a config saved before the key existed (a checkpoint's) gets it
# (:func:`completed`).
LATER_KEYS: dict[str, Any] = {
    "data.max_depth": 6.0,
    "model.transformer.dropout": 0.0,
    "train.trunk_lr": None,
    "pretrain.rooms": None,
    "pretrain.lr": None,
    "model.inputs": None,
    "data.image_normals": None,
    "mincd.keypoint_share": None,
}


class Config(dict):
    """A nested dict with attribute access (``cfg.model.point.voxel_size``)."""

    def __getattr__(self, key: str) -> Any:
        try:
            return self[key]
        except KeyError as err:
            raise AttributeError(f"config has no key {key!r}") from err

    def __setattr__(self, key: str, value: Any) -> None:
        self[key] = value

    def __deepcopy__(self, memo):
        return Config(copy.deepcopy(dict(self), memo))

    def __getstate__(self):
        return dict(self)

    def __setstate__(self, state):
        self.update(state)

    def to_dict(self) -> dict:
        return json.loads(json.dumps(self))


def _wrap(obj: Any) -> Any:
    if isinstance(obj, dict):
        return Config({k: _wrap(v) for k, v in obj.items()})
    if isinstance(obj, list):
        return [_wrap(v) for v in obj]
    return obj


def deep_merge(base: dict, top: dict) -> dict:
    """``top`` over ``base``, recursively for dicts; returns a new dict."""
    out = copy.deepcopy(dict(base))
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_yaml(path: Path) -> dict:
    if not path.is_file():
        raise InputError(path, "profile file not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise InputError(path, f"not valid YAML ({err.__class__.__name__})") from err
    if not isinstance(data, dict):
        raise InputError(path, "expected a mapping at the top level")
    return data


REFERENCE = PROFILE_DIR / "paper.yaml"  # every key a run reads, at its type


def _load_raw(name_or_path: str, seen: tuple[str, ...] = (), check: bool = True) -> dict:
    """The merged profile; with ``check`` each file's keys and value types are checked against
    :data:`REFERENCE` as ``--set`` checks them (:func:`check_profile_file`)."""
    path = Path(name_or_path)
    if not path.suffix:
        if name_or_path not in PROFILES and not (PROFILE_DIR / f"{name_or_path}.yaml").is_file():
            raise InputError(
                f"--profile {name_or_path}", f"expected one of {', '.join(PROFILES)} or a YAML path"
            )
        path = PROFILE_DIR / f"{name_or_path}.yaml"
    data = _read_yaml(path)
    base = data.pop("base", None)
    if check and path.resolve() != REFERENCE.resolve():
        check_profile_file(path, data, _read_yaml(REFERENCE), _nullable())
    if base is None:
        return data
    if not isinstance(base, str):
        raise InputError(
            f"{path}: base", f"expected a profile name or YAML path, found {json.dumps(base)}"
        )
    if base in seen:
        raise InputError(path, f"profile inheritance loops through {base!r}")
    return deep_merge(_load_raw(base, seen + (base,), check), data)


def check_profile_file(
    path: Path,
    data: dict,
    reference: dict,
    nullable: set[tuple[str, ...]],
    prefix: tuple[str, ...] = (),
) -> None:
    """InputError naming ``path`` and the dotted key for a key the reference profile lacks, a
    section that is not a mapping, or a value of another type (the checks of ``--set``)."""
    for key, value in data.items():
        dotted = ".".join(prefix + (str(key),))
        if key not in reference:
            what = "config section" if prefix == () else "config key"
            raise InputError(path, f"no {what} {dotted!r}")
        ref = reference[key]
        if isinstance(ref, dict):
            if not isinstance(value, dict):
                raise InputError(
                    f"{path}: {dotted}", f"expected a config section, found {json.dumps(value)}"
                )
            check_profile_file(path, value, ref, nullable, prefix + (key,))
            continue
        _typed(f"{path}: {dotted}", ref, value, prefix + (key,) in nullable)


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"train.epochs=3"`` -> ``(["train", "epochs"], 3)``; the value is parsed as YAML."""
    if "=" not in text:
        raise InputError(f"--set {text}", "expected KEY.PATH=VALUE")
    key, value = text.split("=", 1)
    try:
        return key.strip().split("."), yaml.safe_load(value)
    except yaml.YAMLError as err:
        raise InputError(
            f"--set {text}", f"expected a YAML value after '=' ({err.__class__.__name__})"
        ) from err


_KINDS = (
    (bool, "true or false"),
    (int, "an integer"),
    (float, "a number"),
    (str, "a string"),
    (list, "a list"),
    (dict, "a config section"),
)


def _kind(value: Any) -> tuple[type, str] | None:
    """The first of :data:`_KINDS` that ``value`` is (bool before int: a bool is an int in
    Python)."""
    return next((k for k in _KINDS if isinstance(value, k[0])), None)


def _typed(where: str, reference: Any, value: Any, nullable: bool) -> Any:
    """``value`` checked against the type of the profile's ``reference`` value; a number for a float
    key becomes a float (``1e-4`` is a string in YAML 1.1), a non-string for a string key its
    text."""
    if value is None and (nullable or reference is None):
        return None
    kind = _kind(reference)
    if kind is None:  # the profile's value is null: any type goes
        return value
    cls, name = kind
    if cls is float and not isinstance(value, bool):
        number = value if isinstance(value, (int, float)) else None
        if isinstance(value, str):
            with contextlib.suppress(ValueError):
                number = float(value)
        if number is not None:
            if not math.isfinite(number):
                raise InputError(where, f"expected a finite number, found {value}")
            return float(number)
    elif cls is str and value is not None and not isinstance(value, (list, dict)):
        return value if isinstance(value, str) else str(value)
    elif _kind(value) == kind:
        if cls is list and reference:
            return [_typed(where, reference[0], v, False) for v in value]
        return value
    null = " or null" if nullable else ""
    has = "" if cls is dict else f" (the profile has {json.dumps(reference)})"
    raise InputError(where, f"expected {name}{null}{has}, found {json.dumps(value)}")


# Ranges of the numeric settings a typo or a sign could break far from the command line (RANSAC with
# -5 iterations, a negative learning rate): (low, high, low inclusive, high inclusive). A list value
# is checked element-wise; null passes (a nullable key's "off").
_POSITIVE_INT, _COUNT = (1, None, True, True), (0, None, True, True)
_POSITIVE, _NONNEGATIVE = (0.0, None, False, True), (0.0, None, True, True)
_SHARE, _UNIT, _OPEN_UNIT = (0.0, 1.0, True, True), (0.0, 1.0, False, True), (0.0, 1.0, True, False)
# OpenCV takes RANSAC's iteration count and its RNG seed as a C int; a larger value is an
# overload error there, not a pose.
INT32_MAX = 2**31 - 1
_RANSAC_ITERATIONS, _RANSAC_SEED = (1, INT32_MAX, True, True), (0, INT32_MAX, True, True)
# Lists a run indexes into (RR at the first threshold decides "registered"): empty is an error.
NONEMPTY: set[str] = {"eval.rr_thresholds"}
RANGES: dict[str, tuple] = {
    **dict.fromkeys(
        (
            "data.max_points",
            "train.epochs",
            "train.batch_size",
            "pretrain.epoch_steps",
            "pretrain.val_pairs_per_room",
            "model.matching.max_patch_points",
            "model.matching.coarse_topk",
            "model.matching.fine_topk",
            "model.matching.patch_pixel_stride",
            "loss.fine.max_correspondences",
            "diffpnp.epro_samples",
            "diffpnp.max_iterations",
            "mincd.num_keypoints",
            "mincd.pose_head.neighbors",
            "bpnp.max_keypoints",
            "bpnp.sinkhorn_iterations",
            "bpnp.max_iterations",
            "trainer.num_nodes",
            "train.max_steps_per_epoch",
            "mincd.max_keypoints_3d",
            "train.checkpoint_every_steps",
        ),
        _POSITIVE_INT,
    ),
    **dict.fromkeys(("eval.ransac_iterations", "bpnp.ransac_iterations"), _RANSAC_ITERATIONS),
    **dict.fromkeys(("eval.ransac_seed", "bpnp.ransac_seed"), _RANSAC_SEED),
    **dict.fromkeys(
        (
            "data.num_workers",
            "diffpnp.start_epoch",
            "model.matching.coarse_min_pairs",
            "model.matching.min_patch_points",
        ),
        _COUNT,
    ),
    **dict.fromkeys(
        ("diffpnp.min_correspondences", "bpnp.min_keypoints"), (4, None, True, True)
    ),  # a PnP needs 4
    **dict.fromkeys(
        (
            "data.matching_radius_3d",
            "data.matching_radius_2d",
            "train.lr",
            "train.trunk_lr",
            "pretrain.lr",
            "eval.ir_threshold",
            "eval.ransac_reprojection_px",
            "eval.rr_thresholds",
            "model.point.voxel_size",
            "loss.fine.positive_radius_3d",
            "loss.fine.positive_radius_2d",
            "loss.fine.negative_radius_3d",
            "loss.fine.negative_radius_2d",
            "bpnp.temperature",
            "bpnp.ransac_threshold",
            "mincd.epochs_factor",
            "mincd.tau_px2",
            "mincd.metric_radius_px",
            "mincd.min_distance_px",
            "data.max_depth",
        ),
        _POSITIVE,
    ),
    **dict.fromkeys(
        (
            "data.augment.rotation",
            "data.augment.translation_std",
            "data.augment.jitter",
            "train.weight_decay",
            "oracle.noise_px",
            "mincd.lambda_key",
            "mincd.lambda_chamfer",
            "mincd.visibility_tolerance",
            "mincd.min_depth",
            "eval.fmr_threshold",
            "mincd.official_key_disks_px",
        ),
        _NONNEGATIVE,
    ),
    **dict.fromkeys(
        ("eval.pir_acceptance_overlap", "oracle.outliers", "model.matching.fine_threshold"), _SHARE
    ),
    **dict.fromkeys(
        (
            "model.point.neighbor_percentile",
            "train.lr_gamma",
            "pretrain.lr_gamma",
            "mincd.score_threshold",
            "mincd.keypoint_share",
        ),
        _UNIT,
    ),
    **dict.fromkeys(
        ("mincd.warmup_share", "bpnp.warmup_share", "model.transformer.dropout"), _OPEN_UNIT
    ),
    **dict.fromkeys(("stage2.steps", "stage2.val_every"), _POSITIVE_INT),
    **dict.fromkeys(("stage2.lr", "stage2.own_lr"), _POSITIVE),
    "stage2.lr_gamma": _UNIT,
}


def _range_text(bounds: tuple) -> str:
    lo, hi, lo_in, hi_in = bounds
    whole = isinstance(lo, int) and not isinstance(lo, bool)
    low = f"{'>=' if lo_in else '>'} {lo}"
    text = f"a whole number {low}" if whole else f"a number {low}"
    return text + (f" and {'<=' if hi_in else '<'} {hi}" if hi is not None else "")


def check_range(where: str, dotted: str, value: Any) -> None:
    """InputError when ``value`` of the dotted key is outside :data:`RANGES` (NaN and infinity
    included) or is an empty list where :data:`NONEMPTY` needs one."""
    bounds = RANGES.get(dotted)
    if bounds is None or value is None:
        return
    if dotted in NONEMPTY and value == []:
        raise InputError(
            where, f"expected a non-empty list of numbers ({_range_text(bounds)}), found []"
        )
    lo, hi, lo_in, hi_in = bounds
    for v in value if isinstance(value, list) else [value]:
        ok = (
            isinstance(v, (int, float))
            and not isinstance(v, bool)
            and math.isfinite(v)
            and (v >= lo if lo_in else v > lo)
            and (hi is None or (v <= hi if hi_in else v < hi))
        )
        if not ok:
            raise InputError(where, f"expected {_range_text(bounds)}, found {json.dumps(value)}")


def _check_ranges(cfg: dict, where: str) -> None:
    for dotted in RANGES:
        node, key = _parent(cfg, dotted)
        check_range(f"{where}: {dotted}", dotted, None if node is None else node.get(key))


def _nullable() -> set[tuple[str, ...]]:
    """Dotted keys that are null in some built-in profile (``train.max_steps_per_epoch``: null =
    the whole split): ``--set KEY=null`` is a valid value there."""
    found: set[tuple[str, ...]] = set()

    def walk(node: dict, prefix: tuple[str, ...]) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, prefix + (key,))
            elif value is None:
                found.add(prefix + (key,))

    for name in (
        PROFILES
    ):  # each built-in file as written (a null in any file is one in the profiles built on it)
        walk(_read_yaml(REFERENCE.parent / f"{name}.yaml"), ())
    return found


def apply_overrides(cfg: dict, overrides: Iterable[str]) -> dict:
    """Applies dotted ``KEY=VALUE`` overrides; unknown keys and values of another type than the
    profile's are an error (typos must not pass, ``ransac_iterations=abc`` must not reach
    RANSAC)."""
    out = copy.deepcopy(dict(cfg))
    nullable = None
    for text in overrides:
        keys, value = parse_override(text)
        node = out
        for k in keys[:-1]:
            if not isinstance(node.get(k), dict):
                raise InputError(f"--set {text}", f"no config section {k!r}")
            node = node[k]
        if keys[-1] not in node:
            raise InputError(f"--set {text}", f"no config key {'.'.join(keys)!r}")
        if value is None and nullable is None:
            nullable = _nullable()
        if node[keys[-1]] is None and ".".join(keys) in RANGES and isinstance(value, str):
            # a numeric key that is null in the profile: 1e-4 is a string in YAML 1.1 (not a
            # number: check_range says what it expected)
            with contextlib.suppress(ValueError):
                value = float(value)
        try:
            node[keys[-1]] = _typed(
                f"--set {text}", node[keys[-1]], value, tuple(keys) in (nullable or ())
            )
            check_range(f"--set {text}", ".".join(keys), node[keys[-1]])
        except InputError as err:
            if (
                ".".join(keys) in PIXEL_KEYS
            ):  # which scale the value is at, in the one line the user reads
                raise InputError(err.where, f"{err.expected} ({SET_NOTE})") from err
            raise
    return out


def load_config(profile: str = "cpu", overrides: Iterable[str] = ()) -> Config:
    """The merged config of a profile (name or YAML path) with dotted overrides applied and the
    pixel quantities at ``data.image_size`` (:func:`~mincd_bench.pixel_scale.scale_pixels`; the
    overridden ones as given)."""
    overrides = list(overrides)
    raw = _load_raw(profile)
    _check_ranges(raw, f"profile {profile}")
    cfg = apply_overrides(raw, overrides)
    cfg = scale_pixels(
        cfg, (".".join(parse_override(o)[0]) for o in overrides), f"profile {profile}"
    )
    cfg = stage2_schedule(cfg, f"profile {profile}")
    cfg["profile"] = profile if not Path(profile).suffix else Path(profile).stem
    return _wrap(cfg)


STAGE2_REPLACES = (
    "train.epochs",
    "train.max_steps_per_epoch",
    "train.lr",
    "train.trunk_lr",
    "train.lr_gamma",
    "mincd.epochs_factor",
    "mincd.warmup_share",
    "bpnp.warmup_share",
    "diffpnp.start_epoch",
)


def stage2_schedule(cfg: dict, where: str = "config") -> dict:
    """With ``stage2.enabled`` (the comparison's stage 2, DESIGN.md 9, docs/comparison.md), the
    config with the section's schedule in the keys every method reads (:data:`STAGE2_REPLACES`): an
    "epoch" is one validation interval of ``stage2.val_every`` steps (``train.max_steps_per_epoch``;
    the train loader then streams permutations of the train pairs across intervals),
    ``train.epochs`` = ``steps / val_every``, ``train.trunk_lr`` = ``stage2.lr``, ``train.lr`` =
    ``stage2.own_lr`` (a variant's own modules; from scratch every weight), ``train.lr_gamma`` per
    interval, and no method has a warm-up (own losses on from step 0, the same number of epochs for
    every method). The section's nulls are resolved in place (so applying it twice changes nothing).
    Off: ``cfg``."""
    s = cfg.get("stage2")
    if not isinstance(s, dict) or not s.get("enabled"):
        return cfg
    out = copy.deepcopy(dict(cfg))
    s, train = out["stage2"], out["train"]
    if s.get("lr") is None:
        s["lr"] = float(train["lr"]) * float(train["lr_gamma"]) ** int(train["epochs"])
    steps, every = s.get("steps"), s.get("val_every")
    if steps is None and every is not None:
        raise InputError(
            f"{where}: stage2.val_every", "expected null when stage2.steps is null (one epoch)"
        )
    if steps is not None:
        every = int(every) if every is not None else int(steps)
        if int(steps) % every:
            raise InputError(
                f"{where}: stage2.steps",
                f"expected a multiple of stage2.val_every ({every}), found {steps}",
            )
        s["val_every"] = every
        train["epochs"] = int(steps) // every
        train["max_steps_per_epoch"] = every
    if s.get("own_lr") is None:
        s["own_lr"] = float(s["lr"])
    if s.get("lr_gamma") is None:
        s["lr_gamma"] = float(train["lr_gamma"])
    train["trunk_lr"], train["lr"], train["lr_gamma"] = (
        float(s["lr"]),
        float(s["own_lr"]),
        float(s["lr_gamma"]),
    )
    if "mincd" in out:
        out["mincd"]["epochs_factor"], out["mincd"]["warmup_share"] = 1.0, 0.0
    if "bpnp" in out:
        out["bpnp"]["warmup_share"] = 0.0
    if "diffpnp" in out:
        out["diffpnp"]["start_epoch"] = 0
    return out


def _parent(cfg: dict, dotted: str) -> tuple[dict | None, str]:
    """``(the section holding dotted's last key or None, that key)``."""
    *path, key = dotted.split(".")
    node: Any = cfg
    for part in path:
        node = node.get(part) if isinstance(node, dict) else None
    return (node if isinstance(node, dict) else None), key


# Keys that never change what a run computes (how often a training saves), so never name it;
# a config saved without one gets this value (:func:`completed`).
NOT_IDENTITY: dict[str, Any] = {"train.checkpoint_every_steps": None}


def identity(cfg: dict) -> dict:
    """``cfg`` (a copy) without the :data:`LATER_KEYS` that hold their earlier value and without
    :data:`NOT_IDENTITY`: the part of a resolved config that names a run."""
    out = copy.deepcopy(dict(cfg))
    for dotted in NOT_IDENTITY:
        node, key = _parent(out, dotted)
        if node is not None:
            node.pop(key, None)
    for dotted, earlier in LATER_KEYS.items():
        node, key = _parent(out, dotted)
        if node is not None and key in node and json.dumps(node[key]) == json.dumps(earlier):
            del node[key]
    if not (out.get("stage2") or {}).get(
        "enabled"
    ):  # a stage2 section that is off changes nothing a run does
        out.pop("stage2", None)
    return out


def completed(cfg: dict) -> dict:
    """A saved resolved config (a checkpoint's) with each :data:`LATER_KEYS` key it lacks, at the
    value it ran with; a config without the key's section is returned as it is."""
    out = copy.deepcopy(dict(cfg))
    for dotted, earlier in {**LATER_KEYS, **NOT_IDENTITY}.items():
        node, key = _parent(out, dotted)
        if node is not None and key not in node:
            node[key] = earlier
    return out
