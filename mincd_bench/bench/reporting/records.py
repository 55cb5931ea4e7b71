"""Run specs and run records (``results/runs/<id>/record.json``), written atomically.

A run is (method, train scenes, test scenes, dataset, profile, seed, overrides); its id hashes
all of that (the resolved config included; of its ``trainer`` section only the values that differ
from the defaults, never the loggers: what is logged does not change the run), so the same run
asked twice maps to the same record and is reused. A dataset given by path is keyed on its
resolved path plus a digest of its prepared metadata.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from dataclasses import asdict, dataclass, field, fields, replace
from datetime import datetime, timezone
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

from mincd_bench.atomic import atomic_write_text  # noqa: F401  (re-exported for the bench modules)
from mincd_bench.config import ROOT, Config
from mincd_bench.errors import InputError

SCHEMA = 2  # 1: ``timings`` held seconds, counts and the reuse flag in one dict of floats
RESULTS = ROOT / "results"  # default; $MINCD_RESULTS overrides it at every call


@dataclass(frozen=True)
class RunSpec:
    """What identifies a run. ``data`` is ``synthetic`` (or a stand-in name) or a dataset path, made
    absolute; scenes are sorted.

    ``test_data`` is where the test scenes come from when that is not ``data`` (a cross-dataset
    run: train on 7-Scenes, test on ScanNet); ``""`` means ``data``. ``checkpoint`` is the sha256
    (16 hex) of the saved model a run tests without training (``eval --checkpoint``); ``""``: the
    run trains (or is the oracle). Both are left out of the ids when empty.
    """

    method: str
    train: tuple[str, ...]
    test: tuple[str, ...]
    data: str = "synthetic"
    profile: str = "cpu"
    seed: int = 0
    overrides: tuple[str, ...] = ()
    test_data: str = ""
    checkpoint: str = ""

    def __post_init__(self):
        object.__setattr__(self, "train", tuple(sorted(self.train)))
        object.__setattr__(self, "test", tuple(sorted(self.test)))
        object.__setattr__(self, "overrides", tuple(sorted(self.overrides)))
        for name in (
            "data",
            "test_data",
        ):  # a dataset path: absolute, so relative and absolute are one run
            object.__setattr__(self, name, _resolved(getattr(self, name)))

    @cached_property
    def _data_digests(self) -> dict[str, str]:
        """:func:`metadata_digest` of each dataset path the run reads (none for a name or a folder
        without metadata): the same folder prepared again with other pairs is other data."""
        out = {}
        for name in ("data", "test_data"):
            if getattr(self, name) and synthetic_name(getattr(self, name)) is None:
                digest = metadata_digest(getattr(self, name))
                if digest is not None:
                    out[name] = digest
        return out

    @cached_property
    def config(self) -> Config:
        """The resolved config of the run (profile files + overrides), read once per spec and passed
        on to whatever executes it (an unknown profile or key: InputError). Shared: not to be edited
        (a method copies what it keeps). ``model.inputs: null`` is resolved for the method (paper
        for +MinCD-Net and MATR+SN: :func:`~mincd_bench.data.inputs.resolve_inputs`), so the id
        names it."""
        from mincd_bench.config import _wrap, load_config
        from mincd_bench.data.inputs import resolve_inputs

        return _wrap(resolve_inputs(load_config(self.profile, self.overrides), self.method))

    @cached_property
    def _config_digest(self) -> str | None:
        """:func:`config_digest` of :attr:`config`; None for an unknown profile or key (the run
        itself reports that when it starts)."""
        try:
            return config_digest(self.config)
        except InputError:
            return None

    @cached_property
    def _init_digest(self) -> str | None:
        """sha256 of the trunk a learned method starts from (``train.init``); None for scratch, the
        oracle, or an unknown profile / missing trunk (the run reports those when it starts)."""
        from mincd_bench.models.trunk import init_digest

        if self.method == "oracle":
            return None
        try:
            return init_digest(self.config)
        except InputError:
            return None

    def _identity(self, drop: tuple[str, ...] = ()) -> dict[str, Any]:
        """The fields that identify the run, plus the config digest, the digest of the prepared
        metadata of every dataset path and the render spec of every embedded synthetic dataset it
        reads, and for a model that reads the point colours and normals the prepared format (their
        estimator): an edited profile, re-prepared data, a new synthetic default or new point
        normals is a new experiment, so old records are not reused."""
        from mincd_bench.data.standins import synthetic_spec

        body = {k: v for k, v in asdict(self).items() if k not in drop}
        body["overrides"] = [
            o for o in self.overrides if not o.startswith("trainer.")
        ]  # in the config digest
        if self._config_digest is not None:
            body["config_digest"] = self._config_digest
        if self._init_digest is not None:
            body["init_sha256"] = self._init_digest
        digests = {k: v for k, v in self._data_digests.items() if k in body}
        if digests:
            body["metadata_sha256"] = digests
        specs = {
            name: spec
            for name in {body.get("data"), body.get("test_data")}
            if name and (spec := synthetic_spec(name)) is not None
        }
        if specs:
            body["synthetic_specs"] = dict(sorted(specs.items()))
        if self._reads_point_attributes:  # the prepared files it reads beyond the points
            from mincd_bench.data.prepare import PREPARED_FORMAT

            body["prepared_format"] = PREPARED_FORMAT
        return body

    @cached_property
    def _reads_point_attributes(self) -> bool:
        """Whether the run's model reads the point colours and normals (``model.inputs=paper``),
        whose estimator the prepared format names (False for an unknown profile or key)."""
        from mincd_bench.data.inputs import inputs_of

        try:
            return inputs_of(self.config) == "paper"
        except InputError:
            return False

    @property
    def run_id(self) -> str:
        body = self._identity(
            drop=tuple(k for k in ("test_data", "checkpoint") if not getattr(self, k))
        )
        text = json.dumps(body, sort_keys=True)
        digest = hashlib.sha256(text.encode()).hexdigest()[:12]
        train = "+".join(self.train) or "none"
        return f"{self.method}-{train}-{self.profile}-s{self.seed}-{digest}"

    @property
    def train_label(self) -> str:
        """The train scenes as the console and the leaderboard name them: ``-`` for a run that
        trains nothing (the oracle, a test of a given checkpoint), ``all`` for every train
        scene."""
        if self.train:
            return "+".join(self.train)
        return "-" if self.method == "oracle" or self.checkpoint else "all"

    @property
    def train_id(self) -> str:
        """Identifies the training alone (no test sets): runs that differ only in what they test
        on share one trained model (``results/trainings/<train_id>``)."""
        body = self._identity(
            drop=("test", "test_data") + (() if self.checkpoint else ("checkpoint",))
        )
        digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
        return f"{self.method}-{'+'.join(self.train) or 'all'}-{self.profile}-s{self.seed}-{digest}"


def config_digest(cfg: dict) -> str:
    """16-hex sha256 of a resolved config (sorted keys), the one config digest of the suite (run
    ids, the trunk's record): keys added to the profiles later left out at their earlier value
    (:func:`~mincd_bench.config.identity`); of its ``trainer`` section only the values that differ
    from the defaults, never the loggers (what is logged does not change the run; ids from before
    the section stay)."""
    from mincd_bench.bench.running.trainer_settings import run_identity
    from mincd_bench.config import identity

    body = {k: v for k, v in identity(cfg).items() if k != "trainer"}
    trainer = run_identity(cfg.get("trainer"))
    if trainer:
        body["trainer"] = trainer
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:16]


def synthetic_name(data: str) -> str | None:
    """``data`` when it names an embedded synthetic dataset (``synthetic``, a stand-in), else
    None."""
    from mincd_bench.data.standins import synthetic_spec

    return data if synthetic_spec(data) is not None else None


def _resolved(data: str) -> str:
    """A dataset path made absolute (``~`` expanded, links resolved); a dataset name or ``""``
    unchanged."""
    if not data or synthetic_name(data) is not None:
        return data
    return str(Path(data).expanduser().resolve())


def metadata_digest(root: str) -> str | None:
    """sha256 (16 hex) of a prepared folder's ``metadata/*.pkl`` (names and bytes); None without
    any."""
    files = sorted(Path(root).joinpath("metadata").glob("*.pkl"))
    stamp = tuple((str(f), f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    return _digest_files(stamp) if files else None


@lru_cache(maxsize=64)
def _digest_files(stamp: tuple[tuple[str, int, int], ...]) -> str:
    """Keyed on (path, mtime, size): a table's many specs on one dataset read its metadata once."""
    digest = hashlib.sha256()
    for name, _, _ in stamp:
        digest.update(Path(name).name.encode() + b"\0" + Path(name).read_bytes())
    return digest.hexdigest()[:16]


def data_provenance(resolved) -> dict:
    """What a record says about its data (a resolved dataset, ``data.registry``): name, path,
    synthetic or real, preparation summary."""
    summary = resolved.summary
    return {
        "name": resolved.name,
        "root": str(resolved.root),
        "synthetic": resolved.synthetic,
        "source": summary.provenance.source if summary else None,
        "parameters": summary.provenance.parameters if summary else None,
        "pairs": summary.pairs if summary else None,
    }


_RESOLVED: dict[str, Path] = {}  # $MINCD_RESULTS -> its absolute path, resolved at its first use


def results_dir() -> Path:
    """The results root: ``$MINCD_RESULTS`` (empty = unset) else :data:`RESULTS`; a relative value
    is made absolute once, against the working directory of its first use, so every path under
    it (a checkpoint a later run reuses) means the same folder from anywhere."""
    value = os.environ.get("MINCD_RESULTS") or str(RESULTS)
    if value not in _RESOLVED:
        _RESOLVED[value] = Path(os.path.abspath(Path(value).expanduser()))
    return _RESOLVED[value]


def root_relative(path: str | Path) -> str:
    """``path`` relative to the results root when it lies under it (what records store), else as
    given."""
    path = Path(path)
    try:
        return Path(os.path.abspath(path)).relative_to(results_dir()).as_posix()
    except ValueError:
        return str(path)


def from_root(text: str | Path) -> Path:
    """A path a record stores (:func:`root_relative`) as a path: relative ones under the results
    root."""
    path = Path(text)
    return path if path.is_absolute() else results_dir() / path


def writable_results_dir() -> Path:
    """The results folder, created if missing; an InputError when no file can be written in it
    (a read-only mount, a path under a file): commands check this before any work."""
    import tempfile

    folder = results_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise InputError(
            f"results folder {folder}",
            f"expected a writable folder ($MINCD_RESULTS moves it), found: {err.strerror or err}",
        ) from err
    return folder


def run_dir(spec: RunSpec) -> Path:
    return results_dir() / "runs" / spec.run_id


def training_dir(spec: RunSpec) -> Path:
    return results_dir() / "trainings" / spec.train_id


def record_path(spec: RunSpec) -> Path:
    return run_dir(spec) / "record.json"


def git_commit(exclude=()) -> str:
    """HEAD of the checkout, "+dirty" when a tracked file differs; ``exclude``: files (paths inside
    the checkout; others are ignored) whose changes do not count."""
    root = ROOT.resolve()
    skip = [
        f":(exclude){Path(p).resolve().relative_to(root)}"
        for p in exclude
        if Path(p).resolve().is_relative_to(root)
    ]
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *skip],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return (
            out.stdout.strip() + ("+dirty" if dirty else "") if out.returncode == 0 else "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def hardware() -> dict[str, Any]:
    import torch

    from mincd_bench.processes import thread_report

    info = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cpu_count": os.cpu_count(),
        "cuda": torch.cuda.is_available(),
        **thread_report(),
    }
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info


@dataclass(frozen=True)
class Timings:
    """Seconds a run spent: testing; for a learned method also preparing its training (data,
    neighbour limits) and training (those of the training it reused, see ``training_reused``)."""

    test_s: float = 0.0
    prepare_s: float | None = None
    train_s: float | None = None


@dataclass(frozen=True)
class Counts:
    """What a learned method's run went through: its test pairs, and its training's optimizer steps,
    epochs, train and validation pairs (None for the oracle and a tested checkpoint)."""

    test_pairs: int | None = None
    train_steps: int | None = None
    epochs: int | None = None
    train_pairs: int | None = None
    val_pairs: int | None = None


def _split_timings(body: dict[str, Any]) -> None:
    """A schema-1 record's ``timings`` (seconds, counts and the 0/1 ``training_reused`` in one dict
    of floats) as this schema's ``timings``, ``counts`` and ``training_reused``, in place."""
    mixed = dict(body.get("timings") or {})
    count_keys = [f.name for f in fields(Counts)]
    body["counts"] = {k: int(mixed.pop(k)) for k in count_keys if k in mixed}
    body["training_reused"] = bool(mixed.pop("training_reused", 0.0))
    body["timings"] = mixed


@dataclass
class RunRecord:
    """Everything a table needs from one run.

    ``metrics`` maps test scene -> metric name -> value (IR, FMR, PIR, RR@0.05, RR@0.1, RRE, RTE,
    pairs); ``mean`` is the mean over test scenes (per-scene first, as the protocol says).
    ``training_reused``: the run tested a training another run had finished (its ``train_s`` and
    ``prepare_s`` were spent there). ``correspondences``: what the test scored, per pair (not part
    of the JSON: :func:`write_record` saves it beside, as ``correspondences.npz``, for
    ``mincd-bench rescore`` and ``figure``).
    """

    spec: RunSpec
    metrics: dict[str, dict[str, float]]
    mean: dict[str, float]
    config: dict[str, Any] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)
    timings: Timings = field(default_factory=Timings)
    counts: Counts = field(default_factory=Counts)
    training_reused: bool = False
    checkpoint: str | None = None
    selection: dict[str, Any] = field(
        default_factory=dict
    )  # the trained checkpoint's epoch and why (bench/running/harness.py)
    training_stats: dict[str, Any] = field(
        default_factory=dict
    )  # the method's training_summary (methods/base.py)
    trainer: dict[str, Any] = field(default_factory=dict)
    git_commit: str = field(default_factory=git_commit)
    hardware: dict[str, Any] = field(default_factory=hardware)
    created: str = field(
        default_factory=lambda: datetime.now(timezone.utc).isoformat(timespec="seconds")
    )
    schema: int = SCHEMA
    correspondences: Any = field(
        default=None, repr=False, compare=False
    )  # a RunCorrespondences, or None

    @property
    def run_id(self) -> str:
        return self.spec.run_id

    def to_json(self) -> str:
        body = asdict(replace(self, correspondences=None))
        body.pop("correspondences")
        body["run_id"] = self.run_id
        return json.dumps(body, indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, body: dict[str, Any]) -> RunRecord:
        """A record from its JSON body; one of schema 1 (``timings`` mixed) reads as this schema."""
        body = dict(body)
        body.pop("run_id", None)
        if body.get("schema", 1) == 1:
            _split_timings(body)
            body["schema"] = SCHEMA
        spec = body.pop("spec")
        spec = RunSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()})
        timings, counts = Timings(**body.pop("timings")), Counts(**body.pop("counts"))
        return cls(spec=spec, timings=timings, counts=counts, **body)


def correspondences_path(spec_or_dir: RunSpec | Path) -> Path:
    """``runs/<id>/correspondences.npz``: the per-pair correspondences of a run's test."""
    from mincd_bench.metrics.correspondences import FILE_NAME

    folder = spec_or_dir if isinstance(spec_or_dir, Path) else run_dir(spec_or_dir)
    return folder / FILE_NAME


def write_record(record: RunRecord) -> Path:
    """Writes the record atomically and returns its path, its correspondences (if any) first, beside
    it (a record on disk means both are complete); a process of rank > 0 of a distributed run (which
    computes the same record) returns the path without writing."""
    from mincd_bench.rank import is_rank_zero

    path = record_path(record.spec)
    if is_rank_zero():
        if record.correspondences is not None:
            record.correspondences.meta["run_id"] = record.run_id
            record.correspondences.save(correspondences_path(record.spec))
        atomic_write_text(path, record.to_json())
    return path


def read_record(path: Path) -> RunRecord:
    try:
        body = json.loads(Path(path).read_text())
        return RunRecord.from_dict(body)
    except (
        OSError,
        ValueError,
        TypeError,
        KeyError,
        AttributeError,
    ) as err:  # ValueError: JSON, UTF-8
        raise InputError(path, f"expected a run record (JSON, schema {SCHEMA}): {err}") from err


def find_record(spec: RunSpec) -> RunRecord | None:
    path = record_path(spec)
    return read_record(path) if path.is_file() else None


def all_records() -> list[RunRecord]:
    return [read_record(p) for p in sorted((results_dir() / "runs").glob("*/record.json"))]


def resolve_run(text: str) -> Path:
    """The run folder named by ``text``: a run id under ``results/runs``, a run folder, or its
    ``record.json``; an InputError when none holds a record."""
    given = Path(text).expanduser()
    for folder in ([given.parent] if given.is_file() else [given]) + [
        results_dir() / "runs" / text
    ]:
        if (folder / "record.json").is_file():
            return folder
    raise InputError(
        text,
        f"expected a run id (a folder of {results_dir() / 'runs'}), a run folder or its "
        "record.json; found no record there",
    )
