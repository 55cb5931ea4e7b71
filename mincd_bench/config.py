"""Profiles (``smoke`` | ``cpu`` | ``paper``) and YAML loading with dotted overrides.

A profile is a YAML file under ``experiments/profiles/``; ``base: NAME`` inherits another
profile and deep-merges on top of it. ``paper`` holds the paper's values; every deviation in
``cpu``/``smoke`` is a size or schedule change of the same code, never a different algorithm.
Every key a run reads, its type, range and history, is declared once in :mod:`mincd_bench.schema`;
``paper.yaml`` holds each at the paper's value (code reads the config directly, no defaults of its
own). A profile file and a ``--set`` are checked against the schema alike. Pixel radii and
thresholds are stated at the paper's 640-wide scale and derived for ``data.image_size`` at load
(:mod:`mincd_bench.pixel_scale`); a ``--set`` value is the value in use.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
from collections.abc import Iterable
from dataclasses import is_dataclass
from pathlib import Path
from typing import Any, get_args, get_origin

import yaml

from mincd_bench import schema
from mincd_bench.errors import InputError
from mincd_bench.pixel_scale import PIXEL_KEYS, SET_NOTE, scale_pixels

ROOT = Path(__file__).resolve().parent.parent
PROFILE_DIR = ROOT / "experiments" / "profiles"
PROFILES = ("smoke", "cpu", "paper")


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


REFERENCE = PROFILE_DIR / "paper.yaml"  # every key of the schema, at the paper's value


def _load_raw(name_or_path: str, seen: tuple[str, ...] = (), check: bool = True) -> dict:
    """The merged profile; with ``check`` each file's keys and value types are checked against
    the schema as ``--set`` checks them (:func:`check_profile_file`)."""
    path = Path(name_or_path)
    if not path.suffix:
        if name_or_path not in PROFILES and not (PROFILE_DIR / f"{name_or_path}.yaml").is_file():
            raise InputError(
                f"--profile {name_or_path}", f"expected one of {', '.join(PROFILES)} or a YAML path"
            )
        path = PROFILE_DIR / f"{name_or_path}.yaml"
    data = _read_yaml(path)
    base = data.pop("base", None)
    if check:
        reference = data if path.resolve() == REFERENCE.resolve() else _read_yaml(REFERENCE)
        data = check_profile_file(path, data, reference)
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
    path: Path, data: dict, reference: dict, prefix: tuple[str, ...] = ()
) -> dict:
    """``data`` (a profile file's keys under ``prefix``) with its values typed by the schema
    (``1e-4`` becomes a number); InputError naming ``path`` and the dotted key for a key the schema
    lacks, a section that is not a mapping, or a value of another type (the checks of ``--set``).
    ``reference``: the paper profile's values under ``prefix``, named in the error."""
    out = {}
    for key, value in data.items():
        dotted = ".".join(prefix + (str(key),))
        spec = SCHEMA.get(dotted)
        if spec is None:
            what = "config section" if prefix == () else "config key"
            raise InputError(path, f"no {what} {dotted!r}")
        where = f"{path}: {dotted}"
        if is_dataclass(spec.kind):
            if not isinstance(value, dict):
                raise InputError(where, f"expected a config section, found {json.dumps(value)}")
            out[key] = check_profile_file(path, value, reference.get(key) or {}, prefix + (key,))
            continue
        out[key] = _typed(where, spec, value, reference.get(key, _UNSHOWN))
    return out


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


_NAMES = {
    bool: "true or false",
    int: "an integer",
    float: "a number",
    str: "a string",
    list: "a list",
}
_UNSHOWN = object()  # no profile value to name in an error


def _typed(where: str, spec: schema.Key, value: Any, shown: Any = _UNSHOWN) -> Any:
    """``value`` checked against the schema type of ``spec``; a number for a float key becomes a
    float (``1e-4`` is a string in YAML 1.1), a non-string for a string key its text. ``shown``: the
    profile's value, named in the error."""
    if value is None and spec.nullable:
        return None
    base = spec.base
    cls = get_origin(base) or base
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
    elif cls is list and isinstance(value, list):
        item = schema.Key(get_args(base)[0])
        first = shown[0] if isinstance(shown, list) and shown else _UNSHOWN
        return [_typed(where, item, v, first) for v in value]
    elif cls in (bool, int) and isinstance(value, cls) and isinstance(value, bool) == (cls is bool):
        return value
    null = " or null" if spec.nullable else ""
    has = "" if shown is _UNSHOWN else f" (the profile has {json.dumps(shown)})"
    raise InputError(where, f"expected {_NAMES[cls]}{null}{has}, found {json.dumps(value)}")


SCHEMA = schema.keys()
# Ranges of the numeric settings a typo or a sign could break far from the command line (RANSAC with
# -5 iterations, a negative learning rate); null passes (a nullable key's "off").
RANGES: dict[str, tuple] = {k: v.bounds for k, v in SCHEMA.items() if v.bounds is not None}
# Lists a run indexes into (RR at the first threshold decides "registered"): empty is an error.
NONEMPTY: set[str] = {k for k, v in SCHEMA.items() if v.nonempty}
# Keys the profiles gained after runs were recorded, at the value every earlier run used. At that
# value a key stays out of the run identity (:func:`identity`), so those runs keep their ids; a
# config saved before the key existed (a checkpoint's) gets it (:func:`completed`).
LATER_KEYS: dict[str, Any] = {
    k: v.since for k, v in SCHEMA.items() if v.identity and v.since is not schema.ALWAYS
}
# Keys that never change what a run computes (how often a training saves), so never name it;
# a config saved without one gets this value (:func:`completed`).
NOT_IDENTITY: dict[str, Any] = {k: v.since for k, v in SCHEMA.items() if not v.identity}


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


def apply_overrides(cfg: dict, overrides: Iterable[str]) -> dict:
    """Applies dotted ``KEY=VALUE`` overrides; unknown keys and values of another type than the
    schema's are an error (typos must not pass, ``ransac_iterations=abc`` must not reach RANSAC).
    A section given a mapping is merged with it, key by key."""
    out = copy.deepcopy(dict(cfg))
    for text in overrides:
        keys, value = parse_override(text)
        node = out
        for k in keys[:-1]:
            if not isinstance(node.get(k), dict):
                raise InputError(f"--set {text}", f"no config section {k!r}")
            node = node[k]
        dotted = ".".join(keys)
        spec = SCHEMA.get(dotted)
        if keys[-1] not in node or spec is None:
            raise InputError(f"--set {text}", f"no config key {dotted!r}")
        try:
            if is_dataclass(spec.kind):
                if not isinstance(value, dict):
                    raise InputError(
                        f"--set {text}", f"expected a config section, found {json.dumps(value)}"
                    )
                node[keys[-1]] = deep_merge(
                    node[keys[-1]], check_profile_file(f"--set {text}", value, {}, tuple(keys))
                )
                continue
            node[keys[-1]] = _typed(f"--set {text}", spec, value, node[keys[-1]])
            check_range(f"--set {text}", dotted, node[keys[-1]])
        except InputError as err:
            if dotted in PIXEL_KEYS:  # which scale the value is at, in the one line the user reads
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
