"""Every method against the MATR control on the same test pairs (DESIGN 9): ``mincd-bench compare``.

The runs are Table 1's of one train scene (``--train office``: the same runs, same ids, as
``mincd-bench run --method M --train office --seed S``): the control (MATR) and each variant, for
every seed. A run's per-pair values come from its saved correspondences
(``runs/<id>/correspondences.npz``, :mod:`mincd_bench.metrics.correspondences`): IR by the
protocol's test of each match, RMSE of the pose the test itself estimated (no RANSAC is run
again), and the success at each RR threshold (RMSE < X m; a failed pose is RMSE ``inf``). Before
they are used they are checked against the run's record: their per-scene means must give the
record's IR and RR exactly (to 1e-9), so a comparison can never rest on other numbers than the
tables.

The paired statistics are :mod:`mincd_bench.metrics.paired`'s: ΔIR, ΔRR@0.05 and ΔRR@0.1 as
means of per-pair differences (seeds averaged per pair), each with a 95 % paired bootstrap interval
(fixed seed), an exact McNemar p for the RR differences, the verdict *resolved* (the interval
excludes 0) and each seed's own difference beside it. :class:`Comparison` writes
``results/bench/comparison/<train>.csv`` (one row per method, seed and test pair, exactly
:data:`CSV_COLUMNS`) and ``<train>.json``; both are functions of the records alone, so a rerun
writes the same bytes. :func:`versus` is what Table 1, the leaderboard and the figure show too.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from mincd_bench.errors import InputError
from mincd_bench.metrics.paired import (
    BOOTSTRAP_SEED,
    CONFIDENCE,
    N_RESAMPLES,
    PairedDifference,
    paired_difference,
)

CONTROL = "matr"
VARIANTS = (
    "diffpnp",
    "bpnp",
    "mincd",
)  # Table 1's variants (--methods may name any other method, matr_sn)
RR_THRESHOLDS = (0.05, 0.1)
RR_METRICS = tuple(f"RR@{t:g}" for t in RR_THRESHOLDS)
METRICS = ("IR",) + RR_METRICS
PAIRED_METRICS = METRICS  # what Table 1's paired section shows
CSV_COLUMNS = ("method", "seed", "scene", "pair", "IR", "RMSE") + RR_METRICS
TABLE = 1  # the runs of a train scene are Table 1's
NONZERO_KEY = ("training_stats", "mincd_losses_nonzero_share")  # in MinCD-Net's run record
# a variant against the control that reads the same inputs (the paper's RGB and normals): what its
# own modules and losses add, the inputs set apart
MATCHED = {"mincd": "matr_sn"}
CHECK_TOL = 1e-9


@dataclass(frozen=True)
class PairRow:
    """One test pair of a run: IR, and RMSE (m) of the pose its test scored (``inf``: failed)."""

    scene: str
    pair: str
    ir: float
    rmse: float

    def value(self, metric: str) -> float:
        """``IR``, or the 0/1 success ``RR@X`` (RMSE < X)."""
        if metric == "IR":
            return self.ir
        return float(self.rmse < float(metric[3:]))


def default_variants() -> tuple[str, ...]:
    from mincd_bench.methods import PAPER_NAMES

    return tuple(m for m in VARIANTS if m in PAPER_NAMES)


def pair_rows(run_folder: Path) -> list[PairRow]:
    """The per-pair values of the run in ``run_folder`` (sorted by scene and pair), checked
    against its record; an InputError when the correspondences are missing, of another run, or do
    not reproduce the record."""
    folder = Path(run_folder)
    files = [folder / "record.json", folder / "correspondences.npz"]
    stamp = tuple(
        (str(f), f.stat().st_mtime_ns, f.stat().st_size) if f.is_file() else (str(f), 0, 0)
        for f in files
    )
    return list(_pair_rows(stamp))


@lru_cache(maxsize=64)
def _pair_rows(stamp: tuple[tuple[str, int, int], ...]) -> tuple[PairRow, ...]:
    """Keyed on (path, mtime, size) of the record and its correspondences: Table 1, the leaderboard
    and the figure of one command read each run once."""
    from mincd_bench.bench.reporting.records import read_record
    from mincd_bench.metrics.correspondences import RunCorrespondences
    from mincd_bench.metrics.registration import inlier_mask_at, pose_errors

    record_file, corr_file = Path(stamp[0][0]), Path(stamp[1][0])
    record = read_record(record_file)
    if not corr_file.is_file():
        raise InputError(
            corr_file,
            f"expected the saved correspondences of run {record.run_id} (a run tested "
            "before they were saved has none: run it again with --force)",
        )
    corr = RunCorrespondences.load(corr_file)
    if corr.meta.get("run_id") not in (None, record.run_id):
        raise InputError(
            corr_file,
            f"expected the correspondences of run {record.run_id}, found those of "
            f"{corr.meta.get('run_id')}",
        )
    threshold = float(corr.meta["eval"]["ir_threshold"])
    rows = []
    for p in corr.pairs:
        pts, pix, z = (np.asarray(a, dtype=np.float64) for a in (p.points, p.pixels, p.pixel_z))
        depth = z > 0
        ir = (
            float(
                inlier_mask_at(
                    pts[depth], pix[depth], z[depth], p.intrinsics, p.cloud_to_camera, threshold
                ).mean()
            )
            if depth.any()
            else 0.0
        )
        estimate = np.asarray(p.estimate, dtype=np.float64)
        rmse = (
            pose_errors(estimate, p.cloud_to_camera, p.moments)[0]
            if np.all(np.isfinite(estimate))
            else math.inf
        )
        rows.append(PairRow(p.scene, p.pair_id, ir, float(rmse)))
    if len({(r.scene, r.pair) for r in rows}) != len(rows):
        raise InputError(corr_file, "expected each test pair once")
    _check_against_record(rows, record, corr_file)
    return tuple(sorted(rows, key=lambda r: (r.scene, r.pair)))


def _check_against_record(rows: list[PairRow], record, where: Path) -> None:
    """The per-scene means of ``rows`` must be the record's IR and RR (the test's own numbers)."""
    by_scene: dict[str, list[PairRow]] = {}
    for r in rows:
        by_scene.setdefault(r.scene, []).append(r)
    if set(by_scene) != set(record.metrics):
        raise InputError(
            where,
            f"expected pairs of the record's test scenes ({', '.join(sorted(record.metrics))}), "
            f"found {', '.join(sorted(by_scene)) or 'none'}",
        )
    for scene, scene_rows in by_scene.items():
        for metric in METRICS:
            want = record.metrics[scene].get(metric)
            if want is None:
                continue
            got = float(np.mean([r.value(metric) for r in scene_rows]))
            if not abs(got - float(want)) <= CHECK_TOL:
                raise InputError(
                    where,
                    f"expected the saved correspondences to reproduce the record's {metric} of "
                    f"{scene} ({float(want):.6g}), found {got:.6g}: run it again with --force",
                )


def seed_values(
    rows: dict[int, list[PairRow]], metric: str
) -> dict[int, dict[tuple[str, str], float]]:
    return {seed: {(r.scene, r.pair): r.value(metric) for r in rs} for seed, rs in rows.items()}


@dataclass(frozen=True)
class Versus:
    """A method against the control: one :class:`~mincd_bench.metrics.paired.PairedDifference` per
    metric."""

    method: str
    control: str
    diffs: dict[str, PairedDifference] = field(hash=False, compare=False)
    means: dict[str, float] = field(
        hash=False, compare=False
    )  # the method's pair means (seeds averaged)

    def get(self, metric: str) -> PairedDifference:
        return self.diffs[metric]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for metric, d in self.diffs.items():
            out[f"delta_{metric}"] = d.delta
            out[f"delta_{metric}_ci"] = [d.ci.low, d.ci.high]
        rr = self.diffs[RR_METRICS[-1]]
        out["mcnemar_p"] = rr.mcnemar.p
        out["resolved"] = rr.resolved
        for metric, d in self.diffs.items():
            if d.mcnemar is not None and metric != RR_METRICS[-1]:
                out[f"mcnemar_p_{metric}"] = d.mcnemar.p
            if metric != RR_METRICS[-1]:
                out[f"resolved_{metric}"] = d.resolved
        out["ci_method"] = {m: d.ci.method for m, d in self.diffs.items()}
        out["discordant"] = {
            m: {"method_only": d.mcnemar.method_only, "control_only": d.mcnemar.control_only}
            for m, d in self.diffs.items()
            if d.mcnemar is not None
        }
        out["per_seed"] = {
            str(s): {m: dict(d.per_seed)[s] for m, d in self.diffs.items()} for s in rr.seeds
        }
        out["per_seed_mcnemar_p"] = {
            str(s): {
                m: dict(d.per_seed_mcnemar_p)[s]
                for m, d in self.diffs.items()
                if d.mcnemar is not None
            }
            for s in rr.seeds
        }
        out["seed_range"] = {m: d.seed_range for m, d in self.diffs.items()}
        out["mean"] = dict(self.means)
        return out


def means(rows: dict[int, list[PairRow]]) -> dict[str, float]:
    """Each metric's mean over the pairs of every seed (seeds averaged per pair first)."""
    return {
        m: float(np.mean([np.mean(list(v.values())) for v in seed_values(rows, m).values()]))
        for m in METRICS
    }


def versus(
    method: str,
    rows: dict[int, list[PairRow]],
    control_rows: dict[int, list[PairRow]],
    control: str = CONTROL,
) -> Versus:
    """``method`` minus the control on every metric (same seeds, same test pairs, else
    InputError)."""
    diffs = {
        m: paired_difference(
            seed_values(rows, m),
            seed_values(control_rows, m),
            f"{m} of {method} vs {control}",
            binary=m != "IR",
        )
        for m in METRICS
    }
    return Versus(method, control, diffs, means(rows))


def paired_text(d: PairedDifference, scale: float = 100.0, decimals: int = 1) -> tuple[str, str]:
    """``("+1.2", "[-0.3, +2.7]")`` in percentage points (``scale`` 100)."""
    f = f"{{:+.{decimals}f}}"
    return f.format(
        d.delta * scale
    ), f"[{f.format(d.ci.low * scale)}, {f.format(d.ci.high * scale)}]"


def _num(v: float) -> str:
    return "inf" if v == math.inf else f"{v:.12g}"


def nonzero_share(record_file: Path) -> Any:
    """``training_stats.mincd_losses_nonzero_share`` of a run record (raw JSON), or None without
    it."""
    try:
        node: Any = json.loads(Path(record_file).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    for key in NONZERO_KEY:
        node = node.get(key) if isinstance(node, dict) else None
    return node


@dataclass
class Comparison:
    """Table 1's runs of one train scene compared with the control (module docstring)."""

    train: str
    profile: str
    data: str
    seeds: tuple[int, ...]
    methods: tuple[str, ...]  # the variants, in order
    runs: dict[str, dict[int, str]]  # method -> seed -> run id (the control's too)
    rows: dict[str, dict[int, list[PairRow]]]
    results: dict[str, Versus]
    nonzero: dict[int, Any] = field(default_factory=dict)  # MinCD-Net's, per seed
    control: str = CONTROL
    matched: dict[str, Versus] = field(default_factory=dict)  # :data:`MATCHED`, where both ran

    @property
    def test_pairs(self) -> int:
        return len(next(iter(self.rows[self.control].values())))

    def per_scene(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for r in next(iter(self.rows[self.control].values())):
            counts[r.scene] = counts.get(r.scene, 0) + 1
        return dict(sorted(counts.items()))

    def nonzero_share(self) -> Any:
        """MinCD-Net's non-zero share: the smallest over seeds when every seed's record has a
        number; the one value for one seed; None when a record lacks it (or MinCD-Net is not
        compared)."""
        values = list(self.nonzero.values())
        if not values or any(v is None for v in values):
            return None
        if len(values) == 1:
            return values[0]
        if all(isinstance(v, (int, float)) for v in values):
            return min(values)
        return None

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for method in (self.control,) + self.methods:
            for seed in self.seeds:
                for r in self.rows[method][seed]:
                    w.writerow(
                        [method, seed, r.scene, r.pair, _num(r.ir), _num(r.rmse)]
                        + [int(r.value(m)) for m in RR_METRICS]
                    )
        return buf.getvalue()

    def to_json(self) -> str:
        body = {
            "train": self.train,
            "profile": self.profile,
            "data": self.data,
            "control": self.control,
            "test_pairs": self.test_pairs,
            "test_pairs_per_scene": self.per_scene(),
            "seeds": list(self.seeds),
            "methods": {m: self.results[m].to_json() for m in self.methods},
            "matched": {
                m: {"control": v.control, **v.to_json()} for m, v in sorted(self.matched.items())
            },
            "control_mean": means(self.rows[self.control]),
            "mincd_losses_nonzero_share": self.nonzero_share(),
            "mincd_losses_nonzero_share_per_seed": {
                str(s): v for s, v in sorted(self.nonzero.items())
            },
            "runs": {
                m: {str(s): i for s, i in sorted(ids.items())} for m, ids in self.runs.items()
            },
            "statistics": {
                "difference": "method - control, mean over test pairs of the seed-averaged "
                "per-pair difference",
                "interval": f"{CONFIDENCE:.0%} paired bootstrap (scipy.stats.bootstrap, BCa, "
                f"{N_RESAMPLES} resamples, seed {BOOTSTRAP_SEED})",
                "mcnemar": "exact, scipy.stats.binomtest on the discordant pairs (two-sided)",
                "resolved": "the interval excludes 0",
            },
        }
        return json.dumps(body, indent=2, sort_keys=True) + "\n"

    def print_rich(self, console) -> None:
        """The side-by-side table (fits 80 columns): Δ in percentage points, interval, per-seed
        range."""
        from rich.table import Table
        from rich.text import Text

        from mincd_bench.methods import PAPER_NAMES

        seeds = ", ".join(map(str, self.seeds))
        table = Table(
            title=f"vs {PAPER_NAMES.get(self.control, self.control)} · train {self.train} · "
            f"{self.test_pairs} test pairs · seeds {seeds}",
            title_justify="left",
        )
        table.add_column("method")
        for m in METRICS:
            table.add_column(f"Δ{m}", justify="right")
        table.add_column("McNemar p\n@.05 / @.1", justify="right")
        rows = [(PAPER_NAMES.get(m, m), self.results[m]) for m in self.methods]
        rows += [
            (f"{PAPER_NAMES.get(m, m)}\nvs {PAPER_NAMES.get(v.control, v.control)}", v)
            for m, v in sorted(self.matched.items())
        ]
        for name, v in rows:
            cells = []
            for m in METRICS:
                d = v.get(m)
                delta, ci = paired_text(d)
                lo, hi = min(s for _, s in d.per_seed), max(s for _, s in d.per_seed)
                text = Text(
                    delta + (" ✓" if d.resolved else ""), style="bold" if d.resolved else None
                )
                text.append(f"\n{ci}")
                if len(d.per_seed) > 1:
                    text.append(f"\n({100 * lo:+.1f}…{100 * hi:+.1f})", style="dim")
                cells.append(text)
            ps = " / ".join(f"{v.get(m).mcnemar.p:.3f}" for m in RR_METRICS)
            table.add_row(name, *cells, ps)
        console.print(table)
        control = means(self.rows[self.control])
        console.print(
            Text(
                f"{PAPER_NAMES.get(self.control, self.control)} (control): "
                + ", ".join(f"{m} {100 * control[m]:.1f} %" for m in METRICS)
                + f" · profile {self.profile} · data {self.data}"
            )
        )
        console.print(
            Text(
                "Δ = method − control in percentage points, seeds averaged per pair; [95 % paired "
                "bootstrap interval]; (…) range of the per-seed Δ; ✓ resolved: the interval "
                "excludes 0; McNemar: exact test of the RR successes"
                + (
                    "; a 'vs' row: against the control that reads the same inputs."
                    if self.matched
                    else "."
                )
            )
        )
        share = self.nonzero_share()
        if self.nonzero:
            console.print(
                Text(
                    f"MinCD-Net's L_key and L_Chamfer non-zero on {100 * share:.1f} % of stage-2 "
                    f"steps"
                    if isinstance(share, (int, float))
                    else "MinCD-Net's non-zero share of L_key and "
                    "L_Chamfer: not in its run records (training_stats)"
                )
            )


def comparison_dir() -> Path:
    from mincd_bench.bench.reporting.records import results_dir

    return results_dir() / "bench" / "comparison"


def write_comparison(comp: Comparison, out_dir: Path | None = None) -> list[Path]:
    """``<train>.csv`` and ``<train>.json`` (atomically) in ``out_dir`` (default
    ``results/bench/comparison``)."""
    from mincd_bench.atomic import atomic_write_text

    out_dir = Path(out_dir or comparison_dir())
    paths = [out_dir / f"{comp.train}.csv", out_dir / f"{comp.train}.json"]
    atomic_write_text(paths[0], comp.to_csv())
    atomic_write_text(paths[1], comp.to_json())
    return paths


def run_command(method: str, train: str, seed: int, profile: str, data: str) -> str:
    extra = f" --profile {profile}" if profile != "cpu" else ""
    extra += f" --data {data}" if data != "synthetic" else ""
    return f"`mincd-bench run --method {method} --train {train} --seed {seed}{extra}`"


def plan_runs(
    train: str, methods: tuple[str, ...], seeds: tuple[int, ...], env
) -> dict[tuple[str, int], Any]:
    """``(method, seed) -> PlannedRun`` of Table 1's setting ``train`` (control first)."""
    from mincd_bench.bench.reporting.plan import RunKey, plan_run
    from mincd_bench.bench.reporting.specs import load_table

    table = load_table(TABLE)
    if train not in table.settings:
        raise InputError(
            f"--train {train}",
            f"expected a train scene of Table {TABLE}: {', '.join(table.settings)}",
        )
    return {
        (m, s): plan_run(table, RunKey(m, train, "", s), env)
        for m in (CONTROL,) + methods
        for s in seeds
    }


def check_methods(methods: tuple[str, ...]) -> tuple[str, ...]:
    from mincd_bench.methods import PAPER_NAMES

    allowed = [m for m in PAPER_NAMES if m not in (CONTROL, "oracle")]
    for m in methods:
        if m not in allowed:
            raise InputError(
                f"--methods {','.join(methods)}",
                f"expected methods to compare with the {CONTROL} "
                f"control, from {', '.join(allowed)}",
            )
    if len(set(methods)) != len(methods) or not methods:
        raise InputError(
            f"--methods {','.join(methods)}", "expected each method once, at least one"
        )
    return methods


def compare(
    train: str,
    methods: tuple[str, ...] | None = None,
    seeds: tuple[int, ...] = (0, 1),
    env=None,
    run_missing: bool = False,
    console=None,
    executor=None,
) -> Comparison:
    """The comparison of Table 1's runs of ``train`` (``env``: profile and data, as ``table``'s). A
    missing run is an InputError naming the ``mincd-bench run`` that makes it, unless
    ``run_missing``, which executes it the way ``table`` does (reusing every finished run)."""
    from mincd_bench.bench.reporting.plan import Environment
    from mincd_bench.bench.reporting.records import run_dir

    env = env or Environment(seeds=tuple(seeds))
    methods = check_methods(tuple(methods or default_variants()))
    planned = plan_runs(train, methods, tuple(seeds), env)
    blocked = [r for r in planned.values() if r.status == "blocked"]
    if blocked:
        raise InputError(
            f"compare --train {train}",
            f"expected runs that can be made here; {blocked[0].describe()}: {blocked[0].reason}",
        )
    todo = [r for r in planned.values() if r.status == "todo"]
    if todo and run_missing:
        from mincd_bench.bench.running.launchers import execute_runs

        outcome = execute_runs(todo, executor, console=console)
        if outcome.failures:
            run_id, error = next(iter(outcome.failures.items()))
            raise InputError(
                f"compare --train {train}",
                f"expected every run to finish; {run_id} failed: {error}",
            )
    elif todo:
        data = env.sources.data
        commands = "; ".join(
            run_command(r.key.method, train, r.key.seed, env.profile, data) for r in todo
        )
        raise InputError(
            f"compare --train {train}",
            f"expected a run record of every method and seed; "
            f"{len(todo)} missing, make them with {commands} "
            f"(or pass --run-missing)",
        )
    runs: dict[str, dict[int, str]] = {}
    rows: dict[str, dict[int, list[PairRow]]] = {}
    for (method, seed), run in planned.items():
        runs.setdefault(method, {})[seed] = run.spec.run_id
        rows.setdefault(method, {})[seed] = pair_rows(run_dir(run.spec))
    results = {m: versus(m, rows[m], rows[CONTROL]) for m in methods}
    matched = {
        m: versus(m, rows[m], rows[c], c) for m, c in MATCHED.items() if m in methods and c in rows
    }
    nonzero = (
        {s: nonzero_share(run_dir(planned[("mincd", s)].spec) / "record.json") for s in seeds}
        if "mincd" in methods
        else {}
    )
    return Comparison(
        train,
        env.profile,
        env.sources.data,
        tuple(seeds),
        methods,
        runs,
        rows,
        results,
        nonzero,
        matched=matched,
    )


def versus_of_specs(
    method: str, method_specs: dict[int, Any], control_specs: dict[int, Any], control: str = CONTROL
) -> tuple[Versus | None, str]:
    """:func:`versus` of two sets of runs (seed -> RunSpec) on the seeds both have, or ``(None, why
    not)``: no common seed, a run without saved correspondences, other test pairs. For Table 1, the
    leaderboard and the figure, which print the reason instead of a number."""
    from mincd_bench.bench.reporting.records import correspondences_path, record_path, run_dir

    seeds = sorted(set(method_specs) & set(control_specs))
    if not seeds:
        return None, f"no seed with a record of both {method} and the {control} control"
    for spec in [method_specs[s] for s in seeds] + [control_specs[s] for s in seeds]:
        if not record_path(spec).is_file():
            return None, f"no record of {spec.run_id} on disk"
        if not correspondences_path(spec).is_file():
            return None, f"no saved correspondences of {spec.run_id} (run it again with --force)"
    try:
        rows = {s: pair_rows(run_dir(method_specs[s])) for s in seeds}
        control_rows = {s: pair_rows(run_dir(control_specs[s])) for s in seeds}
        return versus(method, rows, control_rows, control), ""
    except InputError as err:
        return None, err.expected


def summary_line(v: Versus, metrics: tuple[str, ...] = ("IR", RR_METRICS[-1])) -> str:
    """``ΔIR +1.2 [-0.3, +2.7] · ΔRR@0.1 +0.0 [-2.1, +2.1] pp · resolved: ΔIR`` (percentage
    points)."""
    parts = [f"Δ{m} " + " ".join(paired_text(v.get(m))) for m in metrics]
    resolved = [f"Δ{m}" for m in metrics if v.get(m).resolved]
    return " · ".join(parts) + " pp · resolved: " + (", ".join(resolved) or "none")
