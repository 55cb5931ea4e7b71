"""Executes one :class:`RunSpec` and returns its :class:`RunRecord` (the caller writes it).

``oracle`` evaluates perturbed GT correspondences; every learned method trains on the spec's
train scenes and tests on its test scenes (``mincd_bench.methods.train``).
"""

from __future__ import annotations

import time

from mincd_bench.bench.records import RunRecord, RunSpec, training_dir
from mincd_bench.config import load_config
from mincd_bench.metrics.correspondences import RunCorrespondences, eval_settings, first_seen
from mincd_bench.metrics.protocol import aggregate


def data_provenance(resolved) -> dict:
    """What a record says about its data: name, path, synthetic or real, preparation summary."""
    summary = resolved.summary
    return {"name": resolved.name, "root": str(resolved.root), "synthetic": resolved.synthetic,
            "source": summary.provenance.source if summary else None,
            "parameters": summary.provenance.parameters if summary else None,
            "pairs": summary.pairs if summary else None}


def execute_oracle(spec: RunSpec, progress: bool = True) -> RunRecord:
    from rich.progress import Progress

    from mincd_bench.bench.progress import reporter
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.metrics.oracle import Oracle

    cfg = load_config(spec.profile, spec.overrides)
    dm = I2PDataModule(cfg, spec.test_data or spec.data, test_scenes=list(spec.test) or None, seed=spec.seed,
                       splits=("test",))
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
        task = bar.add_task(f"oracle on {len(dm.datasets['test'])} pairs", total=len(dm.datasets["test"]))
        pairs = Oracle(cfg, spec.seed).evaluate(dm.datasets["test"], progress=step, keep=kept)
    per_scene, mean = aggregate(pairs, cfg.eval.fmr_threshold, tuple(cfg.eval.rr_thresholds))
    corr = RunCorrespondences(first_seen(kept), {"method": "oracle", "eval": eval_settings(cfg.eval)})
    return RunRecord(spec=spec, metrics=per_scene, mean=mean, config=cfg.to_dict(),
                     data=data_provenance(dm.resolved), timings={"test_s": time.perf_counter() - start},
                     correspondences=corr)


def data_needs(specs) -> dict[str, dict]:
    """Synthetic stand-in name -> what the runs ``specs`` read of it (split -> scenes, None = all),
    the union over the runs; datasets given by path are not listed (nothing to render)."""
    from mincd_bench.data.registry import ALIASES, SYNTHETIC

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
    (announced first; see :func:`~mincd_bench.data.registry.ensure_synthetic`)."""
    from mincd_bench.data.registry import ensure_synthetic

    for name, need in data_needs(specs).items():
        ensure_synthetic(name, progress, need=need)


def execute(spec: RunSpec, progress: bool = True, resume: bool = True) -> RunRecord:
    """Runs ``spec`` to completion. A learned method's training goes to ``results/trainings/<train_id>``
    and is shared by runs that only test elsewhere (``resume``: continue an interrupted training).
    The synthetic data the run reads (train and test) is rendered first, in one go."""
    ensure_run_data([spec], progress)
    if spec.method == "oracle":
        return execute_oracle(spec, progress)
    from mincd_bench.methods.train import train_and_test

    return train_and_test(spec, training_dir(spec), progress=progress, resume=resume)


execute.data_step = ensure_run_data  # what the table runner calls first, in its own process (runner.execute_runs)
