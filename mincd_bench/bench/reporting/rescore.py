"""Recomputes a run's metrics from its saved correspondences with other RANSAC settings (no model
run).

Researchers compare RANSAC settings this way: ``mincd-bench rescore RUN --ransac-iterations N
--reprojection-px X`` reads ``runs/<id>/correspondences.npz``, scores every pair again by the
test's own code (:meth:`~mincd_bench.metrics.correspondences.PairCorrespondences.score`), in the
order the test counted them, and aggregates as the protocol does: with the record's own settings
it gives the record's metrics exactly. IR and PIR do not depend on RANSAC; nor do a pair scored
with the method's own pose (a pose head), nor a method's own metrics (MinCD-Net's keypoint
precision, ...), which are carried over from the record. The result goes to a JSON of its own
beside the record (``rescored-ransac<N>-px<X>-seed<S>.json``); the record is never touched.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from mincd_bench.bench.reporting.records import (
    RunRecord,
    atomic_write_text,
    correspondences_path,
    git_commit,
    read_record,
)
from mincd_bench.errors import InputError
from mincd_bench.metrics.correspondences import RunCorrespondences, ScoreSettings
from mincd_bench.metrics.protocol import aggregate
from mincd_bench.schema import INT32_MAX

PROTOCOL_KEYS = ("pairs", "IR", "FMR", "PIR", "RRE", "RTE")  # with RR@X: what aggregate() computes


@dataclass
class Rescored:
    """A run's metrics recomputed with ``settings`` (the record's were ``record_settings``)."""

    run_id: str
    record: str
    settings: dict[str, Any]
    record_settings: dict[str, Any]
    metrics: dict[str, dict[str, float]]
    mean: dict[str, float]
    own_pose_pairs: int = 0
    carried: list[str] = field(default_factory=list)
    git_commit: str = field(default_factory=git_commit)
    created: str = field(
        default_factory=lambda: datetime.now(timezone.utc).isoformat(timespec="seconds")
    )

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)


def check_settings(iterations: int | None, reprojection_px: float | None, seed: int | None) -> None:
    """InputError for a RANSAC setting RANSAC cannot take."""
    if iterations is not None and not 1 <= iterations <= INT32_MAX:
        raise InputError(
            f"--ransac-iterations {iterations}", f"expected an integer >= 1 and <= {INT32_MAX}"
        )
    if reprojection_px is not None and not (math.isfinite(reprojection_px) and reprojection_px > 0):
        raise InputError(
            f"--reprojection-px {reprojection_px:g}", "expected a finite number of pixels > 0"
        )
    if seed is not None and not 0 <= seed <= INT32_MAX:
        raise InputError(f"--seed {seed}", f"expected an integer >= 0 and <= {INT32_MAX}")


def rescore(
    record: RunRecord,
    corr: RunCorrespondences,
    iterations: int | None = None,
    reprojection_px: float | None = None,
    seed: int | None = None,
    source: str = "",
) -> Rescored:
    """The record's metrics recomputed from ``corr``; a setting left None is the record's own."""
    check_settings(iterations, reprojection_px, seed)
    if corr.meta.get("run_id") not in (None, record.run_id):
        raise InputError(
            source or record.run_id,
            f"expected the correspondences of run {record.run_id}, found "
            f"those of {corr.meta.get('run_id')}",
        )
    if not corr.pairs:
        raise InputError(
            source or record.run_id,
            "expected saved correspondences of at least one pair, found none",
        )
    own = ScoreSettings.from_eval(corr.meta["eval"])
    new = ScoreSettings(
        own.ir_threshold,
        own.ransac_iterations if iterations is None else int(iterations),
        own.ransac_reprojection_px if reprojection_px is None else float(reprojection_px),
        own.ransac_seed if seed is None else int(seed),
        own.fmr_threshold,
        own.rr_thresholds,
    )
    pairs = [p.score(new) for p in corr.pairs]
    per_scene, mean = aggregate(pairs, new.fmr_threshold, new.rr_thresholds)
    computed = set(PROTOCOL_KEYS) | {k for k in mean if k.startswith("RR@")}
    carried = sorted({k for m in record.metrics.values() for k in m if k not in computed})
    for scene, values in per_scene.items():
        values.update({k: v for k, v in record.metrics.get(scene, {}).items() if k in carried})
    mean.update({k: v for k, v in record.mean.items() if k in carried})
    return Rescored(
        record.run_id,
        source,
        asdict(new),
        asdict(own),
        per_scene,
        mean,
        sum(p.own_pose is not None for p in corr.pairs),
        carried,
    )


def rescore_path(run_dir: Path, settings: dict[str, Any]) -> Path:
    return Path(run_dir) / (
        f"rescored-ransac{settings['ransac_iterations']}-px{settings['ransac_reprojection_px']:g}"
        f"-seed{settings['ransac_seed']}.json"
    )


def rescore_run(
    run_dir: Path,
    iterations: int | None = None,
    reprojection_px: float | None = None,
    seed: int | None = None,
) -> tuple[Rescored, Path]:
    """Rescores the run in ``run_dir`` and writes the result beside its record;
    ``(result, path)``."""
    check_settings(iterations, reprojection_px, seed)
    record = read_record(Path(run_dir) / "record.json")
    corr = RunCorrespondences.load(correspondences_path(Path(run_dir)))
    result = rescore(
        record, corr, iterations, reprojection_px, seed, source=str(Path(run_dir) / "record.json")
    )
    path = rescore_path(run_dir, result.settings)
    atomic_write_text(path, result.to_json())
    return result, path
