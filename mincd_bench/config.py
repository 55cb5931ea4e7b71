"""Profiles (``smoke`` | ``cpu`` | ``paper``) and YAML loading with dotted overrides.

A profile is a YAML file under ``experiments/profiles/``; ``base: NAME`` inherits another
profile and deep-merges on top of it. ``paper`` holds the paper's values; every deviation in
``cpu``/``smoke`` is a size or schedule change of the same code, never a different algorithm.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path
from typing import Any, Iterable

import yaml

from mincd_bench.errors import InputError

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

    def digest(self) -> str:
        """Stable 16-hex hash of the whole config (sorted keys)."""
        return hashlib.sha256(json.dumps(self, sort_keys=True).encode()).hexdigest()[:16]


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


def _load_raw(name_or_path: str, seen: tuple[str, ...] = ()) -> dict:
    path = Path(name_or_path)
    if not path.suffix:
        if name_or_path not in PROFILES and not (PROFILE_DIR / f"{name_or_path}.yaml").is_file():
            raise InputError(f"--profile {name_or_path}", f"expected one of {', '.join(PROFILES)} or a YAML path")
        path = PROFILE_DIR / f"{name_or_path}.yaml"
    data = _read_yaml(path)
    base = data.pop("base", None)
    if base is None:
        return data
    if base in seen:
        raise InputError(path, f"profile inheritance loops through {base!r}")
    return deep_merge(_load_raw(base, seen + (base,)), data)


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"train.epochs=3"`` -> ``(["train", "epochs"], 3)``; the value is parsed as YAML."""
    if "=" not in text:
        raise InputError(f"--set {text}", "expected KEY.PATH=VALUE")
    key, value = text.split("=", 1)
    try:
        return key.strip().split("."), yaml.safe_load(value)
    except yaml.YAMLError as err:
        raise InputError(f"--set {text}", f"expected a YAML value after '=' ({err.__class__.__name__})") from err


_KINDS = ((bool, "true or false"), (int, "an integer"), (float, "a number"), (str, "a string"),
          (list, "a list"), (dict, "a config section"))


def _kind(value: Any) -> tuple[type, str] | None:
    """The first of :data:`_KINDS` that ``value`` is (bool before int: a bool is an int in Python)."""
    return next((k for k in _KINDS if isinstance(value, k[0])), None)


def _typed(where: str, reference: Any, value: Any, nullable: bool) -> Any:
    """``value`` checked against the type of the profile's ``reference`` value; a number for a float
    key becomes a float (``1e-4`` is a string in YAML 1.1), a non-string for a string key its text."""
    if value is None and (nullable or reference is None):
        return None
    kind = _kind(reference)
    if kind is None:  # the profile's value is null: any type goes
        return value
    cls, name = kind
    if cls is float and not isinstance(value, bool):
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
    elif cls is str and value is not None and not isinstance(value, (list, dict)):
        return value if isinstance(value, str) else str(value)
    elif _kind(value) == kind:
        if cls is list and reference:
            return [_typed(where, reference[0], v, False) for v in value]
        return value
    null = " or null" if nullable else ""
    has = "" if cls is dict else f" (the profile has {json.dumps(reference)})"
    raise InputError(where, f"expected {name}{null}{has}, found {json.dumps(value)}")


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

    for name in PROFILES:
        walk(_load_raw(name), ())
    return found


def apply_overrides(cfg: dict, overrides: Iterable[str]) -> dict:
    """Applies dotted ``KEY=VALUE`` overrides; unknown keys and values of another type than the
    profile's are an error (typos must not pass, ``ransac_iterations=abc`` must not reach RANSAC)."""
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
        node[keys[-1]] = _typed(f"--set {text}", node[keys[-1]], value, tuple(keys) in (nullable or ()))
    return out


def load_config(profile: str = "cpu", overrides: Iterable[str] = ()) -> Config:
    """The merged config of a profile (name or YAML path) with dotted overrides applied."""
    cfg = apply_overrides(_load_raw(profile), overrides)
    cfg["profile"] = profile if not Path(profile).suffix else Path(profile).stem
    return _wrap(cfg)
