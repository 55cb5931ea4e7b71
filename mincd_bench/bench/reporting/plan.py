"""Plans the runs of paper tables: which runs a table's cells need, and whether each exists, can run
or not.

A table's cells name runs by ``(method, setting, variant, seed)`` (:class:`RunKey`); each becomes a
:class:`~mincd_bench.bench.reporting.records.RunSpec` whose record, if it exists, is reused (same
id): the run is ``done``, else ``todo``. A run that cannot be made here is ``blocked`` with the
reason the table prints ("needs the ScanNet path (--data-scannet PATH)", a scene the data lacks, a
config key that does not exist). :mod:`mincd_bench.bench.runner` executes a plan,
:mod:`mincd_bench.bench.reporting.tables` renders it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from mincd_bench.bench.reporting.records import RunSpec, record_path
from mincd_bench.bench.reporting.specs import (
    STANDINS,
    DataSources,
    TableSpec,
    Variant,
    scene_matches,
)
from mincd_bench.errors import InputError


@dataclass(frozen=True)
class RunKey:
    """How a table cell names a run; ``variant`` ``""`` = no overrides."""

    method: str
    setting: str
    variant: str
    seed: int


@dataclass
class PlannedRun:
    """A run a table needs: ``done`` (its record exists), ``todo`` or ``blocked`` (``reason``)."""

    key: RunKey
    spec: RunSpec | None
    status: str
    reason: str = ""
    what: str = ""

    def describe(self) -> str:
        variant = f" [{self.key.variant}]" if self.key.variant else ""
        return f"{self.key.method}{variant} · {self.what} · seed {self.key.seed}"


@dataclass
class TablePlan:
    table: TableSpec
    runs: dict[RunKey, PlannedRun]

    def distinct(self) -> list[PlannedRun]:
        """One entry per distinct run (cells of several settings may name the same run, e.g. the
        oracle)."""
        seen, out = set(), []
        for run in self.runs.values():
            ident = (run.describe(), run.reason) if run.status == "blocked" else run.spec.run_id
            if ident not in seen:
                seen.add(ident)
                out.append(run)
        return out


@lru_cache(maxsize=256)
def config_problem(
    profile: str, overrides: tuple[str, ...], needs: tuple[str, ...] = ()
) -> str | None:
    """Why ``overrides`` cannot apply to ``profile`` (an unknown key), or a ``needs`` key that is
    null."""
    from mincd_bench.config import load_config

    try:
        cfg = load_config(profile, overrides)
    except InputError as err:
        return f"config: {err.expected} ({err.where}) in profile {profile}"
    for key in needs:
        node: Any = cfg
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is None:
            return f"needs config `{key}` (set it in the profile)"
    return None


def list_scenes(source: str) -> dict[str, list[str]]:
    """Split -> scene names of a prepared dataset folder (real data only)."""
    from mincd_bench.data.prepared import available_scenes

    return available_scenes(source)


@dataclass
class Environment:
    """Everything a plan depends on besides the table specs (injectable for tests)."""

    sources: DataSources = field(default_factory=DataSources)
    profile: str = "cpu"
    seeds: tuple[int, ...] = (0,)
    overrides: tuple[str, ...] = ()  # added to every run (the table command's Trainer options)
    check_config: Callable[[str, tuple[str, ...], tuple[str, ...]], str | None] = config_problem
    scene_lister: Callable[[str], dict[str, list[str]]] = list_scenes


def _resolve_scenes(
    env: Environment, source: str, split: str, wanted: tuple[str, ...]
) -> tuple[tuple[str, ...], str]:
    """Table scene names -> the data's names (``kitchen`` -> ``redkitchen``) for a real path; or a
    reason."""
    if not wanted or source in STANDINS:
        return wanted, ""
    try:
        present = env.scene_lister(source).get(split, [])
    except InputError as err:
        return (), f"{err}"
    out = []
    for s in wanted:
        hit = next((p for p in present if scene_matches(s, p)), None)
        if hit is None:
            return (
                (),
                f"scene `{s}` is not in the {split} split of {source} (it has "
                f"{', '.join(present) or 'none'})",
            )
        out.append(hit)
    return tuple(out), ""


def plan_run(table: TableSpec, key: RunKey, env: Environment) -> PlannedRun:
    """The :class:`PlannedRun` of one key (blocked with a reason when it cannot run here)."""
    setting = table.settings[key.setting]
    variant = table.variants.get(key.variant) or Variant("")
    oracle = key.method == "oracle"
    what = (
        f"test {setting.test.describe()}"
        if oracle
        else f"train {setting.train.describe()} → test {setting.test.describe()}"
    )

    def blocked(reason: str, spec: RunSpec | None = None) -> PlannedRun:
        return PlannedRun(key, spec, "blocked", reason, what)

    src = env.sources
    train_src, test_src = src.source(setting.train.dataset), src.source(setting.test.dataset)
    if not oracle and train_src is None:
        return blocked(src.missing(setting.train.dataset))
    if test_src is None:
        return blocked(src.missing(setting.test.dataset))
    train: tuple[str, ...] = ()
    if not oracle:
        train, why = _resolve_scenes(env, train_src, "train", setting.train.scenes)
        if why:
            return blocked(why)
    test, why = _resolve_scenes(env, test_src, "test", setting.test.scenes)
    if why:
        return blocked(why)
    data = test_src if oracle else train_src
    spec = RunSpec(
        method=key.method,
        train=train,
        test=test,
        data=data,
        profile=env.profile,
        seed=key.seed,
        overrides=tuple(variant.overrides) + tuple(env.overrides),
        test_data="" if test_src == data else test_src,
    )
    problem = env.check_config(env.profile, spec.overrides, variant.needs)
    if problem:
        return blocked(problem, spec)
    return PlannedRun(key, spec, "done" if record_path(spec).is_file() else "todo", "", what)


def plan_table(table: TableSpec, env: Environment) -> TablePlan:
    """Every run the table's cells need, for every seed, in layout order."""
    runs: dict[RunKey, PlannedRun] = {}
    for _, _, _, _, _, cell in table.cells():
        if cell.source != "run" or cell.method is None:
            continue
        for seed in env.seeds:
            key = RunKey(cell.method, cell.setting, cell.variant or "", seed)
            if key not in runs:
                runs[key] = plan_run(table, key, env)
    return TablePlan(table, runs)
