"""Executes one :class:`RunSpec` into its :class:`RunRecord`, and the one path that writes it.

:func:`run_and_write` is how every run is made, by ``mincd-bench run`` and ``eval`` as by each run
of a table (:mod:`mincd_bench.bench.running.launchers`): under the run's lock, an existing record is
reused, else the executor makes one (default :func:`execute`) and it is written atomically.

:func:`execute` resolves nothing itself: the spec's config (:attr:`RunSpec.config`, resolved once
per spec, also for its id) goes to what runs it. ``oracle`` evaluates perturbed GT correspondences;
a learned method trains on the spec's train scenes and tests on its test scenes through the
Lightning harness (:mod:`mincd_bench.bench.running.harness`); :func:`evaluate_checkpoint` tests a
saved model. The records of all three are built here.
"""

from __future__ import annotations

import hashlib
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mincd_bench.bench.reporting.records import (
    Counts,
    RunRecord,
    RunSpec,
    Timings,
    data_provenance,
    find_record,
    run_dir,
    training_dir,
    write_record,
)
from mincd_bench.bench.running.lock import run_lock, training_lock
from mincd_bench.config import apply_overrides, completed, load_config
from mincd_bench.errors import InputError
from mincd_bench.rank import is_rank_zero

Executor = Callable[..., RunRecord]  # executor(spec, progress=bool) -> RunRecord (not written)


@dataclass
class Written:
    """What :func:`run_and_write` did: the run's record, and whether it existed already (reused)."""

    record: RunRecord
    reused: bool


def run_and_write(
    spec: RunSpec, executor: Executor | None = None, force: bool = False, progress: bool = True
) -> Written:
    """Reuses the spec's record if it exists (unless ``force``, which first drops the run's folder
    and its training's), else executes it with ``executor`` (default :func:`execute`) and writes the
    record atomically (its correspondences beside it); all under the run's lock
    (:mod:`mincd_bench.bench.running.lock`): a run another process is executing is waited for, and
    its record reused. Under DDP every rank runs this (Lightning re-runs the command); rank 0 alone
    deletes and writes (a later rank starts while rank 0 trains: its ``force`` must not delete)."""
    executor = executor or execute
    with run_lock(spec.run_id):
        if force and is_rank_zero():
            shutil.rmtree(run_dir(spec), ignore_errors=True)
            shutil.rmtree(training_dir(spec), ignore_errors=True)
        existing = find_record(spec)  # another runner may have finished it while this one waited
        if existing is not None:
            return Written(existing, reused=True)
        record = executor(spec, progress=progress)
        if record.spec.run_id != spec.run_id:
            raise RuntimeError(
                f"the executor returned the record of {record.spec.run_id}, not {spec.run_id}"
            )
        write_record(record)
        return Written(record, reused=False)


def execute(
    spec: RunSpec, progress: bool = True, resume: bool = True, retrain: bool = False
) -> RunRecord:
    """Runs ``spec`` to completion. A learned method's training goes to
    ``results/trainings/<train_id>`` and is shared by runs that only test elsewhere (``resume``:
    continue an interrupted training); committed stage-2 weights that match the spec stand for it
    unless ``retrain`` (:mod:`mincd_bench.bench.running.stage2`). The synthetic data the run reads
    (train and test) is rendered first, in one go."""
    from mincd_bench.bench.running.stage2 import find_committed
    from mincd_bench.processes import apply_threads

    apply_threads()  # from the CPUs free now, before any torch work
    committed = None if retrain or spec.method == "oracle" else find_committed(spec)[0]
    ensure_run_data(
        [spec if committed is None else replace(spec, checkpoint="committed")], progress
    )  # no train data
    if spec.method == "oracle":
        return execute_oracle(spec, progress)
    return train_and_test(
        spec, training_dir(spec), progress=progress, resume=resume, retrain=retrain
    )


def execute_oracle(spec: RunSpec, progress: bool = True) -> RunRecord:
    from rich.progress import Progress

    from mincd_bench.bench.running.progress import reporter
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.metrics.correspondences import RunCorrespondences, eval_settings, first_seen
    from mincd_bench.metrics.oracle import Oracle
    from mincd_bench.metrics.protocol import aggregate

    cfg = spec.config
    dm = I2PDataModule(
        cfg,
        spec.test_data or spec.data,
        test_scenes=list(spec.test) or None,
        seed=spec.seed,
        splits=("test",),
    )
    dm.prepare_data()
    dm.setup("test")
    target = reporter()  # a table's worker: the steps go to the parent's display

    def step(i: int, n: int) -> None:
        bar.update(task, completed=i)
        if target is not None:
            target.progress("oracle", i, n, force=i == n)

    start = time.perf_counter()
    kept: list = []
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task(
            f"oracle on {len(dm.datasets['test'])} pairs", total=len(dm.datasets["test"])
        )
        pairs = Oracle(cfg, spec.seed).evaluate(dm.datasets["test"], progress=step, keep=kept)
    per_scene, mean = aggregate(pairs, cfg.eval.fmr_threshold, tuple(cfg.eval.rr_thresholds))
    corr = RunCorrespondences(
        first_seen(kept), {"method": "oracle", "eval": eval_settings(cfg.eval)}
    )
    return RunRecord(
        spec=spec,
        metrics=per_scene,
        mean=mean,
        config=cfg.to_dict(),
        data=data_provenance(dm.resolved),
        timings=Timings(test_s=time.perf_counter() - start),
        correspondences=corr,
    )


def train_and_test(
    spec: RunSpec,
    train_dir: Path,
    progress: bool = True,
    resume: bool = True,
    retrain: bool = False,
) -> RunRecord:
    """Trains (or reuses the finished training in ``train_dir``, or committed stage-2 weights that
    match the spec unless ``retrain``), then tests on ``spec.test`` of ``spec.test_data`` (or
    ``spec.data``), both with the spec's ``trainer`` settings; the record's ``trainer`` holds what
    each resolved to (``fit``: the training's, also when reused; ``test``)."""
    from mincd_bench.bench.running.harness import (
        evaluate_on,
        finished,
        run_datamodule,
        say,
        train,
    )
    from mincd_bench.bench.running.stage2 import find_committed
    from mincd_bench.data.inputs import describe, inputs_record
    from mincd_bench.models.trunk import training_lr

    cfg = spec.config
    say(describe(cfg))
    committed, why_not = (None, None) if retrain else find_committed(spec)
    if committed is not None:
        say(
            f"using the committed stage-2 weights {committed.relative()} (sha256 "
            f"{committed.record['sha256'][:12]}, {committed.record['dtype']}) instead of training "
            f"(--retrain trains)"
        )
        trained = committed.trained()
        dm = run_datamodule(spec, cfg, train=False)
    else:
        if why_not:
            say(f"training: {why_not}")
        with training_lock(
            spec.train_id
        ):  # a run testing the same training elsewhere waits, then reuses it
            dm = run_datamodule(spec, cfg, train=not finished(train_dir))
            trained = train(spec, cfg, train_dir, progress, resume, dm=dm)
    info = trained.info
    test_s, tested = evaluate_on(trained.model, dm, progress, train_dir, cfg.get("trainer"))
    data = {
        **data_provenance(dm.resolved_for("test")),
        "train": info.train_data,
        "train_scenes": info.train_scenes,
        "init": {"from": info.init, "sha256": info.init_sha256, "lr": training_lr(cfg)},
        "inputs": inputs_record(cfg),
    }
    if committed is not None:
        data["weights"] = {
            "committed": committed.relative(),
            "sha256": committed.record["sha256"],
            "dtype": committed.record["dtype"],
        }
    return _record(
        trained.model,
        spec,
        data,
        Timings(test_s=test_s, prepare_s=info.prepare_s, train_s=info.train_s),
        info.checkpoint,
        {"fit": info.trainer, "test": tested},
        selection=info.selection,
        counts=Counts(
            test_pairs=len(dm.datasets["test"]),
            train_steps=info.train_steps,
            epochs=info.epochs,
            train_pairs=info.train_pairs,
            val_pairs=info.val_pairs,
        ),
        training_reused=trained.reused,
        training_stats=info.training_stats,
    )


def _record(
    model,
    spec: RunSpec,
    data: dict[str, Any],
    timings: Timings,
    checkpoint,
    trainer: dict,
    selection: dict | None = None,
    counts: Counts | None = None,
    training_reused: bool = False,
    training_stats: dict | None = None,
) -> RunRecord:
    """The record of a tested model (its test results and correspondences; ``training_stats``: the
    training's :meth:`~mincd_bench.methods.base.MatrMethod.training_summary`)."""
    per_scene, mean = model.test_results()
    correspondences = (
        model.test_correspondences()
    )  # every rank: under DDP it gathers (rank 0 writes)
    return RunRecord(
        spec=spec,
        metrics=per_scene,
        mean=mean,
        config=model.cfg.to_dict(),
        data=data,
        timings=timings,
        counts=counts or Counts(),
        training_reused=training_reused,
        checkpoint=str(checkpoint) if checkpoint else None,
        trainer=trainer,
        selection=dict(selection or {}),
        training_stats=dict(training_stats or {}),
        correspondences=correspondences,
    )


def read_checkpoint(path: Path) -> dict:
    """The checkpoint's contents (read once, tensors only); an empty, truncated or foreign file is
    an InputError, not a pickle traceback."""
    import torch

    where = f"--checkpoint {path}"
    if Path(path).stat().st_size == 0:
        raise InputError(where, "expected a Lightning checkpoint (.ckpt), found an empty file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - unpickling foreign bytes raises anything (KeyError, EOFError, ...)
        raise InputError(
            where,
            f"expected a Lightning checkpoint (.ckpt), found an unreadable file "
            f"({type(err).__name__})",
        ) from err
    if (
        not isinstance(blob, dict)
        or "state_dict" not in blob
        or "cfg" not in blob.get("hyper_parameters", {})
    ):
        raise InputError(
            where, "expected a mincd-bench checkpoint (.ckpt), found no state_dict and config in it"
        )
    cfg = blob["hyper_parameters"]["cfg"]
    if not isinstance(cfg, dict) or not isinstance(cfg.get("eval"), dict):
        found = f"of type {type(cfg).__name__}" if not isinstance(cfg, dict) else "without one"
        raise InputError(
            where,
            "expected a mincd-bench checkpoint (.ckpt) whose config is a mapping with an eval "
            f"section, found a config {found}",
        )
    return blob


@dataclass
class CheckpointRun:
    """A saved model to test: the spec that names its run (by the checkpoint's sha256) and the
    model built from it, with what to test it on as given."""

    spec: RunSpec
    model: Any
    checkpoint: Path
    data: str
    test_scenes: tuple[str, ...]


def check_finite(model, where: str) -> None:
    """InputError naming the first weight of ``model`` with a NaN or an infinity (a diverged
    training's weights score as if nothing registered)."""
    for name, tensor in model.state_dict().items():
        if tensor.is_floating_point() and not bool(tensor.isfinite().all()):
            bad = int((~tensor.isfinite()).sum())
            raise InputError(
                where,
                f"expected finite weights, found {bad} of {tensor.numel()} values of {name} "
                "NaN or infinite",
            )


def load_checkpoint_run(
    checkpoint: Path,
    data: str = "synthetic",
    test_scenes: Sequence[str] = (),
    overrides: Sequence[str] = (),
    profile: str = "cpu",
) -> CheckpointRun:
    """The model of a checkpoint and the spec of its test on ``test_scenes`` of ``data``. A trunk
    file (``mincd-bench pretrain``) is MATR of ``profile`` with the trunk's weights and neighbour
    limits, not fine-tuned."""
    from mincd_bench.methods import method_class
    from mincd_bench.models.trunk import is_trunk, load_trunk_into

    if is_trunk(checkpoint):
        from mincd_bench.methods.base import MatrMethod

        method, hparams = "matr", {}
        model = MatrMethod(load_config(profile, ["train.init=scratch", *overrides]))
        model.hparams.neighbor_limits = load_trunk_into(model, checkpoint)["neighbor_limits"]
    else:
        blob = read_checkpoint(checkpoint)
        hparams = blob.get("hyper_parameters", {})
        method = hparams.pop("method_key", "matr")
        if (
            overrides
        ):  # before the model is built: its modules read their settings when constructed;
            # a checkpoint saved before a key existed gets it first (config.LATER_KEYS), so --set
            # reaches it
            hparams["cfg"] = apply_overrides(completed(hparams["cfg"]), overrides)
        model = method_class(method)(**hparams)
        try:
            model.load_state_dict(blob["state_dict"])
        except RuntimeError as err:
            raise InputError(
                f"--checkpoint {checkpoint}",
                f"expected the weights of a {method} model: {str(err).splitlines()[0]}",
            ) from err
    check_finite(model, f"--checkpoint {checkpoint}")
    spec = RunSpec(
        method=method,
        train=tuple(hparams.get("train_scenes", ())),
        test=tuple(test_scenes),
        data=data,
        profile=str(model.cfg.get("profile", "cpu")),
        overrides=tuple(overrides),
        checkpoint=hashlib.sha256(Path(checkpoint).read_bytes()).hexdigest()[:16],
    )
    return CheckpointRun(spec, model, Path(checkpoint), data, tuple(test_scenes))


def checkpoint_record(
    run: CheckpointRun, progress: bool = True, trainer: dict | None = None
) -> RunRecord:
    """Tests the checkpoint's model; its record (not written). ``trainer``: where to test (a
    ``trainer`` section; None: the defaults)."""
    from mincd_bench.bench.running.harness import evaluate_on, test_datamodule

    dm = test_datamodule(run.model.cfg, run.data, run.test_scenes)
    test_s, tested = evaluate_on(run.model, dm, progress, trainer=trainer or {})
    return _record(
        run.model,
        run.spec,
        data_provenance(dm.resolved),
        Timings(test_s=test_s),
        run.checkpoint,
        {"test": tested},
    )


def evaluate_checkpoint(
    checkpoint: Path,
    data: str = "synthetic",
    test_scenes: Sequence[str] = (),
    overrides: Sequence[str] = (),
    progress: bool = True,
    trainer: dict | None = None,
    profile: str = "cpu",
) -> RunRecord:
    """Tests a saved model on ``test_scenes`` of ``data`` (:func:`load_checkpoint_run`, then
    :func:`checkpoint_record`); the record is returned, not written."""
    return checkpoint_record(
        load_checkpoint_run(checkpoint, data, test_scenes, overrides, profile), progress, trainer
    )


def data_needs(specs) -> dict[str, dict]:
    """Synthetic stand-in name -> what the runs ``specs`` read of it (split -> scenes, None = all),
    the union over the runs; datasets given by path are not listed (nothing to render)."""
    from mincd_bench.data.standins import ALIASES, SYNTHETIC

    out: dict[str, dict] = {}

    def add(data: str, split: str, scenes) -> None:
        name = ALIASES.get(data, data)
        if name not in SYNTHETIC:
            return
        need = out.setdefault(name, {})
        if not scenes or (split in need and need[split] is None):
            need[split] = None  # every scene
        else:
            need[split] = tuple(sorted(set(need.get(split) or ()) | set(scenes)))

    for spec in specs:
        if spec.method != "oracle" and not spec.checkpoint:
            add(spec.data, "train", spec.train)
        add(spec.test_data or spec.data, "test", spec.test)
    return out


def ensure_run_data(specs, progress: bool = True) -> None:
    """Renders and prepares, before any training, what of the synthetic stand-ins the runs read
    (announced first; see :func:`~mincd_bench.data.render_plan.ensure_synthetic`)."""
    from mincd_bench.data.render_plan import ensure_synthetic

    for name, need in data_needs(specs).items():
        ensure_synthetic(name, progress, need=need)


# what the table runner calls first, in its own process (launchers.execute_runs)
execute.data_step = ensure_run_data
