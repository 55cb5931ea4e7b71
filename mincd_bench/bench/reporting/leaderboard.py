"""``results/LEADERBOARD.md`` + ``.csv``: every run record, grouped by data and setting, ranked by
RR then IR.

A group is (train data, test data, train scenes, test scenes, profile); an entry is a method with
its config overrides (and, for an ``eval --checkpoint`` record, the checkpoint), its score the
mean +- std over seeds of per-record scores. A record's score is the mean over its *unseen* test
scenes (those not trained on; all of them when every one was seen), per scene first, of IR and RR,
RR being RR@0.1 on RGB-D V2 test data and RR@0.05 otherwise (the paper's thresholds). The ``oracle``
(GT correspondences with noise) is each group's upper bound: its record on the same test data and
profile, scored on the group's scenes; it is never ranked. The paper's numbers (Tables 1-4, real
datasets) are reference rows: inline in groups on real data of the same setting, and all together in
the last section; never ranked with ours. Every row says its profile and its data (synthetic or
real, and which). Smoke-profile runs (tests' sizes, numbers that mean nothing) are listed but never
ranked, and get no paper rows beside them.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from mincd_bench.bench.reporting.baselines import load_baselines, paper_value
from mincd_bench.bench.reporting.records import (
    RunRecord,
    all_records,
    atomic_write_text,
    results_dir,
)
from mincd_bench.bench.reporting.specs import DATASETS, STANDINS, load_table, scene_matches
from mincd_bench.methods import PAPER_NAMES

REFERENCE_TABLES = (
    1,
    2,
    3,
    4,
)  # the method comparisons; the ablations (5-7) are MinCD-Net variants
KIND_HINTS = {
    "rgbdv2": ("rgbd-scenes", "rgbdv2", "rgbd_v2", "rgbd-v2"),
    "scannet": ("scannet",),
    "realsense": ("realsense", "self-collected"),
    "7scenes": ("7scenes", "7-scenes", "sevenscenes"),
}
CSV_FIELDS = (
    "group",
    "kind",
    "rank",
    "entry",
    "method",
    "overrides",
    "profile",
    "data",
    "train_data",
    "test_data",
    "train",
    "test",
    "rr_metric",
    "RR",
    "RR_std",
    "IR",
    "IR_std",
    "seeds",
    "runs",
    "source",
)


def dataset_kind(data: str, name: str = "") -> str | None:
    """Dataset key of a RunSpec data string (a stand-in name, or a path/name with a recognisable
    hint)."""
    if data in STANDINS:
        return STANDINS[data]
    text = f"{name} {data}".lower()
    for kind, hints in KIND_HINTS.items():
        if any(h in text for h in hints):
            return kind
    return None


def data_label(data: str, name: str = "") -> str:
    kind = dataset_kind(data, name)
    title = DATASETS[kind].name if kind else "data"
    return f"{title} (synthetic stand-in `{data}`)" if data in STANDINS else f"{title} `{data}`"


def is_smoke(profile: str) -> bool:
    """The ``smoke`` profile (by name or a YAML file named so): sizes for tests, never ranked."""
    return Path(profile).stem == "smoke"


def _data_text(data: str, provenance: dict | None) -> str:
    """``synthetic `NAME_OR_PATH` `` or ``real `PATH` ``: a synthetic folder given by path says
    so."""
    synthetic = data in STANDINS or bool((provenance or {}).get("synthetic"))
    return f"{'synthetic' if synthetic else 'real'} `{data}`"


def record_data(record: RunRecord) -> str:
    """What a record ran on: its train data, and ``→`` its test data when that is other data."""
    prov = record.data if isinstance(record.data, dict) else {}
    test_data = record.spec.test_data
    if record.spec.method == "oracle" or not test_data or test_data == record.spec.data:
        return _data_text(test_data or record.spec.data, prov)
    return f"{_data_text(record.spec.data, prov.get('train'))} → {_data_text(test_data, prov)}"


def method_label(method: str) -> str:
    return PAPER_NAMES.get(method, method)


@dataclass
class Entry:
    kind: str  # ours | oracle | paper
    label: str
    method: str = ""
    overrides: tuple[str, ...] = ()
    rr: float | None = None
    ir: float | None = None
    rr_std: float | None = None
    ir_std: float | None = None
    seeds: tuple[int, ...] = ()
    runs: tuple[str, ...] = ()
    source: str = ""
    rank: str = ""
    profile: str = ""
    data: str = ""


@dataclass
class Group:
    label: str
    rr_metric: str
    key: tuple = ()
    real: bool = False
    signature: tuple | None = (
        None  # (train kind, train scenes, test kind) for matching the paper's settings
    )
    profile: str = ""
    entries: list[Entry] = field(default_factory=list)


def _scored_scenes(record: RunRecord) -> list[str]:
    """The record's unseen test scenes (all of them on other data, or when every one was trained
    on)."""
    cross = bool(record.spec.test_data) and record.spec.test_data != record.spec.data
    scenes = [
        s
        for s in record.metrics
        if cross or not any(scene_matches(t, s) or t == s for t in record.spec.train)
    ]
    return scenes or list(record.metrics)


def record_score(
    record: RunRecord, rr_metric: str, scenes: list[str] | None = None
) -> tuple[float | None, float | None]:
    """``(RR, IR)`` of a record: mean over ``scenes`` (default: its unseen test scenes), per scene
    first."""
    metrics = record.metrics
    scenes = _scored_scenes(record) if scenes is None else scenes

    def mean(metric: str) -> float | None:
        vals = [
            float(metrics[s][metric])
            for s in scenes
            if s in metrics and metric in metrics[s] and not math.isnan(float(metrics[s][metric]))
        ]
        return sum(vals) / len(vals) if vals else None

    return mean(rr_metric), mean("IR")


def _mean_std(values: list[float | None]) -> tuple[float | None, float | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return None, None
    m = sum(vals) / len(vals)
    return m, (
        math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else None
    )


def _oracle_entry(o: RunRecord, rr: float, ir: float) -> Entry:
    """An oracle record's row: the protocol's upper bound, never ranked."""
    label = method_label("oracle") + (
        f" [{', '.join(o.spec.overrides)}]" if o.spec.overrides else ""
    )
    return Entry(
        "oracle",
        label + " — upper bound",
        "oracle",
        o.spec.overrides,
        rr,
        ir,
        seeds=(o.spec.seed,),
        runs=(o.run_id,),
        source="run records",
        rank="bound",
        profile=o.spec.profile,
        data=record_data(o),
    )


def _rank_key(e: Entry):
    return (
        -(e.rr if e.rr is not None else -math.inf),
        -(e.ir if e.ir is not None else -math.inf),
        e.label,
    )


def build_groups(records: list[RunRecord]) -> list[Group]:
    """Our groups (ranked), each with its oracle upper bound; oracle-only data get a group of their
    own."""
    learned = [r for r in records if r.spec.method != "oracle"]
    oracles = [r for r in records if r.spec.method == "oracle"]
    by_group: dict[tuple, list[RunRecord]] = {}
    for r in learned:
        s = r.spec
        by_group.setdefault((s.data, s.test_data or s.data, s.train, s.test, s.profile), []).append(
            r
        )
    groups, attached = [], set()
    for key in sorted(by_group):
        data, test_data, train, test, profile = key
        recs = by_group[key]
        name = recs[0].data.get("name", "") if isinstance(recs[0].data, dict) else ""
        test_kind = dataset_kind(test_data, name if test_data == data else "")
        rr_metric = DATASETS[test_kind].rr if test_kind else "RR@0.05"
        label = (
            f"train {data_label(data, name)}: {recs[0].spec.train_label} → test "
            f"{data_label(test_data) if test_data != data else 'same data'}: "
            f"{'+'.join(test) or 'all'} · profile {profile}"
        )
        smoke = is_smoke(profile)
        if smoke:
            label += " (smoke: test sizes, not ranked)"
        g = Group(
            label,
            rr_metric,
            key,
            real=not smoke and "real `" in record_data(recs[0]),  # paper rows beside it
            signature=(dataset_kind(data, name), tuple(train), test_kind),
            profile=profile,
        )
        by_entry: dict[tuple, list[RunRecord]] = {}
        for r in recs:
            by_entry.setdefault((r.spec.method, r.spec.overrides, r.spec.checkpoint), []).append(r)
        for (method, overrides, checkpoint), rs in by_entry.items():
            rs = sorted(rs, key=lambda r: r.spec.seed)
            scores = [record_score(r, rr_metric) for r in rs]
            rr, rr_std = _mean_std([s[0] for s in scores])
            ir, ir_std = _mean_std([s[1] for s in scores])
            label_e = (
                method_label(method)
                + (f" [{', '.join(overrides)}]" if overrides else "")
                + (f" (eval of checkpoint {checkpoint[:8]})" if checkpoint else "")
            )
            g.entries.append(
                Entry(
                    "ours",
                    label_e,
                    method,
                    overrides,
                    rr,
                    ir,
                    rr_std,
                    ir_std,
                    tuple(r.spec.seed for r in rs),
                    tuple(r.run_id for r in rs),
                    "run records",
                    profile=profile,
                    data=record_data(rs[0]),
                )
            )
        g.entries.sort(key=_rank_key)
        for k, e in enumerate(g.entries, start=1):
            e.rank = "—" if smoke else str(k)
        scenes = _scored_scenes(recs[0])
        for o in oracles:
            if (
                o.spec.data == test_data
                and o.spec.profile == profile
                and all(s in o.metrics for s in scenes)
            ):
                g.entries.insert(0, _oracle_entry(o, *record_score(o, rr_metric, scenes)))
                attached.add(o.run_id)
        groups.append(g)
    for o in sorted(oracles, key=lambda r: r.run_id):
        if o.run_id in attached:
            continue
        kind = dataset_kind(o.spec.data, o.data.get("name", "") if isinstance(o.data, dict) else "")
        rr_metric = DATASETS[kind].rr if kind else "RR@0.05"
        groups.append(
            Group(
                f"test {data_label(o.spec.data)}: {'+'.join(o.spec.test) or 'all'} · profile "
                f"{o.spec.profile} (oracle only)",
                rr_metric,
                profile=o.spec.profile,
                entries=[_oracle_entry(o, *record_score(o, rr_metric, list(o.metrics)))],
            )
        )
    return groups


def paper_groups(tables=REFERENCE_TABLES) -> list[Group]:
    """The paper's aggregate IR/RR per setting of Tables 1-4 (AVG†/Average/whole-set cells),
    ranked."""
    out = []
    for number in tables:
        spec, baselines = load_table(number), load_baselines(number)
        found: dict[str, dict[str, dict[str, tuple[float | None, str]]]] = {}
        for block, _i, row, _j, col, cell in spec.cells():
            if (
                not cell.setting
                or not cell.metric
                or (cell.scenes is not None and len(cell.scenes) < 2)
            ):
                continue
            pv = paper_value(baselines, block.id, row.label, col.label, cell.metric)
            if pv is None or not (pv.metric == "IR" or pv.metric.startswith("RR")):
                continue
            entry = row.label if block.method_axis == "rows" else col.label
            slot = "IR" if pv.metric == "IR" else "RR"
            found.setdefault(cell.setting, {}).setdefault(entry, {})[slot] = (pv.value, pv.metric)
        for setting_name, entries in found.items():
            setting = spec.settings[setting_name]
            metrics = sorted({m for e in entries.values() for v, m in e.values() if m != "IR"})
            g = Group(
                f"Table {number} ({spec.label}): train {setting.train.describe()} → test "
                f"{setting.test.describe()}",
                "/".join(metrics) or "RR",
                real=True,
                signature=(setting.train.dataset, setting.train.scenes, setting.test.dataset),
                profile="published",
            )
            for label, vals in entries.items():
                rr = vals.get("RR", (None, ""))
                note = f" (RR at {rr[1][3:]} m)" if rr[1] and len(metrics) > 1 else ""
                g.entries.append(
                    Entry(
                        "paper",
                        f"{label} (paper){note}",
                        rr=rr[0],
                        ir=vals.get("IR", (None,))[0],
                        source=f"baselines/table{number}.csv",
                        profile="published",
                        data=f"real ({DATASETS[setting.test.dataset].name}, the paper's)",
                    )
                )
            g.entries.sort(key=_rank_key)
            for k, e in enumerate(g.entries, start=1):
                e.rank = str(k)
            out.append(g)
    return out


def _f(v: float | None, std: float | None = None) -> str:
    if v is None:
        return "—"
    return f"{v:.3f}" + (f" ± {std:.3f}" if std is not None else "")


def _row(g: Group, e: Entry) -> list:
    return [
        g.label,
        e.kind,
        e.rank,
        e.label,
        e.method,
        " ".join(e.overrides),
        e.profile,
        e.data,
        g.key[0] if g.key else "",
        g.key[1] if g.key else "",
        "+".join(g.key[2]) if g.key else "",
        "+".join(g.key[3]) if g.key else "",
        g.rr_metric,
        "" if e.rr is None else f"{e.rr:.6g}",
        "" if e.rr_std is None else f"{e.rr_std:.6g}",
        "" if e.ir is None else f"{e.ir:.6g}",
        "" if e.ir_std is None else f"{e.ir_std:.6g}",
        " ".join(map(str, e.seeds)),
        " ".join(e.runs),
        e.source,
    ]


def render_leaderboard(
    records: list[RunRecord], references: list[Group] | None = None
) -> tuple[str, str]:
    """``(markdown, csv)`` of the leaderboard."""
    references = paper_groups() if references is None else references
    groups = build_groups(records)
    md = [
        "# Leaderboard",
        "",
        f"{len(records)} run records, grouped by data and setting, ranked by RR then IR (mean over "
        f"the unseen test scenes, per scene first; RR@0.1 on RGB-D V2, else RR@0.05; mean ± std "
        "over seeds). The oracle (GT correspondences with noise) is the upper bound of its group "
        "and is not ranked. The paper's numbers are reference rows marked (paper): on the real "
        "datasets, as published; synthetic stand-ins are never the paper's data.",
        "",
    ]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_FIELDS)
    if not groups:
        md += ["No run records yet (`make table1`, `mincd-bench run ...`).", ""]
    for g in groups:
        rows = list(g.entries)
        if g.real:
            rows += [e for ref in references if ref.signature == g.signature for e in ref.entries]
        md += [
            f"## {g.label}",
            "",
            f"| rank | method | profile | data | {g.rr_metric} | IR | seeds | runs |",
            "|---:|:---|:---|:---|---:|---:|---:|:---|",
        ]
        for e in rows:
            rank = "ref" if e.kind == "paper" else e.rank
            md.append(
                f"| {rank} | {e.label} | {e.profile} | {e.data} | {_f(e.rr, e.rr_std)} | "
                f"{_f(e.ir, e.ir_std)} | {len(e.seeds) or '—'} | {', '.join(e.runs) or e.source} |"
            )
            w.writerow(_row(g, e))
        md.append("")
    md += ["## The paper's numbers (real datasets, as published)", ""]
    for g in references:
        md += [
            f"### {g.label}",
            "",
            f"| rank | method | profile | data | {g.rr_metric} | IR |",
            "|---:|:---|:---|:---|---:|---:|",
        ]
        for e in g.entries:
            md.append(
                f"| {e.rank} | {e.label} | {e.profile} | {e.data} | {_f(e.rr)} | {_f(e.ir)} |"
            )
            w.writerow(_row(g, e))
        md.append("")
    return "\n".join(md), buf.getvalue()


def write_leaderboard(
    out_dir: Path | None = None, records: list[RunRecord] | None = None
) -> list[Path]:
    """Writes ``LEADERBOARD.md`` and ``LEADERBOARD.csv`` (atomically) under ``results/``."""
    out_dir = Path(out_dir or results_dir())
    md, table = render_leaderboard(all_records() if records is None else records)
    paths = [out_dir / "LEADERBOARD.md", out_dir / "LEADERBOARD.csv"]
    atomic_write_text(paths[0], md)
    atomic_write_text(paths[1], table)
    return paths
