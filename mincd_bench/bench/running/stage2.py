"""Committed stage-2 weights: what a comparison's stage-2 training leaves, for reuse by `run`.

A stage-2 training (``stage2.enabled``, DESIGN.md 9, docs/comparison.md) takes hours on 2 cores;
its final weights are committed as ``results/stage2/<train>/<method>-seed<k>.pt`` with a record
``<method>-seed<k>.json`` beside it (:data:`FORMAT`):

- the weights file: ``{"format", "method", "hyper_parameters" (config, neighbour limits, train
  scenes: what the method is built from), "state_dict" (every tensor of the LightningModule,
  floats in ``dtype``), "dtype"}``, read with ``weights_only=True``;
- the record: its sha256, dtype, the spec's :func:`weight_key` (method, train scenes, seed,
  profile, config digest, trunk sha256, data version), the training's ``trained.json``, the
  test it was committed with and the fp32-vs-fp16 check (:func:`compare_tests`). Paths in it are
  repo- or data-root-relative (:func:`portable`), never a machine's.

fp16 is used when storing in it leaves the test unchanged (every pair's RR outcomes, every
mean metric at the tables' 3 decimals), else fp32. ``mincd-bench run`` of a spec whose key matches
a committed file tests it instead of training (:func:`find_committed`; ``--retrain`` trains).
``$MINCD_STAGE2`` moves the folder (tests).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from mincd_bench.atomic import atomic_path, atomic_write_text
from mincd_bench.config import ROOT
from mincd_bench.errors import InputError

FORMAT = "mincd-bench-stage2/1"
DTYPES = ("auto", "float16", "float32")
MEANS_COMPARED = ("IR", "FMR", "PIR", "RMSE")  # with every RR@ key; the tables print 3 decimals


def committed_root() -> Path:
    """``results/stage2`` of the repository (``$MINCD_STAGE2`` moves it)."""
    return Path(os.environ.get("MINCD_STAGE2", ROOT / "results" / "stage2"))


def weights_path(spec) -> Path:
    """``<committed_root>/<train>/<method>-seed<k>.pt`` of a run spec."""
    return committed_root() / ("+".join(spec.train) or "all") / f"{spec.method}-seed{spec.seed}.pt"


def weight_key(spec) -> dict[str, Any]:
    """What a committed weight must match to stand for the spec's training: method, train scenes,
    seed, profile, the resolved config's digest (stage-2 settings included), the trunk's sha256 and
    the data version (the synthetic stand-in's render spec, or a dataset path's metadata digest;
    never the path itself), and for a model that reads point colours and normals the prepared
    format (their estimator)."""
    from mincd_bench.bench.reporting.records import synthetic_name
    from mincd_bench.data.prepare import PREPARED_FORMAT
    from mincd_bench.data.standins import synthetic_spec

    named = synthetic_name(spec.data)
    return json.loads(
        json.dumps(
            {
                "method": spec.method,
                "train": list(spec.train),
                "seed": int(spec.seed),
                "profile": spec.profile,
                "config_digest": spec._config_digest,
                "init_sha256": spec._init_digest,
                "data": named,
                "data_spec": synthetic_spec(named) if named else None,
                "metadata_sha256": None if named else spec._data_digests.get("data"),
                **({"prepared_format": PREPARED_FORMAT} if spec._reads_point_attributes else {}),
            },
            default=str,
        )
    )


def key_mismatch(a: dict, b: dict) -> list[str]:
    """The fields in which two :func:`weight_key` s differ."""
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def portable(obj: Any) -> Any:
    """``obj`` with every absolute path made repo-relative (``results/...``), data-root-relative
    (``$MINCD_DATA/...``) or, outside both, reduced to its name: a record holds no machine's
    paths."""
    from mincd_bench.data.standins import data_home

    if isinstance(obj, dict):
        return {k: portable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [portable(v) for v in obj]
    if isinstance(obj, str) and obj.startswith("/"):
        path = Path(obj)
        for base, prefix in ((data_home(), "$MINCD_DATA/"), (ROOT, "")):
            try:
                return prefix + str(path.resolve().relative_to(Path(base).resolve()))
            except ValueError:
                continue
        return path.name
    return obj


# ----------------------------------------------------------------------------- weights


def save_weights(path: Path, model, dtype: str) -> str:
    """Writes ``model`` (a method's LightningModule) as a stage-2 weights file, floats in ``dtype``
    (``float16`` | ``float32``); returns its sha256."""
    from mincd_bench.models.trunk import sha256_file

    cast = torch.float16 if dtype == "float16" else torch.float32
    state = {
        k: (v.detach().cpu().to(cast) if v.is_floating_point() else v.detach().cpu())
        for k, v in model.state_dict().items()
    }
    hparams = json.loads(json.dumps(dict(model.hparams)))
    hparams.pop("method_key", None)
    blob = {
        "format": FORMAT,
        "method": model.method_key,
        "hyper_parameters": hparams,
        "state_dict": state,
        "dtype": dtype,
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)
    return sha256_file(path)


def load_weights(path: Path):
    """The method's LightningModule a stage-2 weights file holds (floats back in the module's own
    dtype); InputError for a file of another kind."""
    from mincd_bench.methods import method_class

    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is the same user error
        raise InputError(
            path,
            f"expected stage-2 weights ({FORMAT}), found an unreadable file ({type(err).__name__})",
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise InputError(path, f"expected stage-2 weights of format {FORMAT}")
    model = method_class(blob["method"])(**blob["hyper_parameters"])
    own = model.state_dict()
    model.load_state_dict(
        {k: v.to(own[k].dtype) if k in own else v for k, v in blob["state_dict"].items()},
        strict=True,
    )
    return model


def rounded_copy(model, dtype=torch.float16):
    """A copy of ``model`` whose float tensors went through ``dtype`` and back (what loading a file
    stored in ``dtype`` gives)."""
    import copy

    twin = copy.deepcopy(model)
    with torch.no_grad():
        for t in list(twin.parameters()) + list(twin.buffers()):
            if t.is_floating_point():
                t.copy_(t.to(dtype).to(t.dtype))
    return twin


# ----------------------------------------------------------------------------- the fp16 check


def _test_summary(model) -> dict[str, Any]:
    """The last test of ``model``: its means and, per pair, IR, RMSE and each RR outcome."""
    _, mean = model.test_results()
    thresholds = tuple(float(t) for t in model.cfg.eval.rr_thresholds)
    pairs = {
        p.pair_id: {
            "IR": float(p.ir),
            "RMSE": float(p.rmse),
            **{f"RR@{t:g}": int(p.rmse < t) for t in thresholds},
        }
        for p in model.test_metric.pairs()
    }
    return {
        "mean": {k: float(v) for k, v in mean.items() if isinstance(v, (int, float))},
        "pairs": pairs,
    }


def compare_tests(a: dict[str, Any], b: dict[str, Any], decimals: int = 3) -> dict[str, Any]:
    """fp32 test ``a`` vs fp16 test ``b`` (:func:`_test_summary`): ``unchanged`` when both hold the
    same pairs, each with the same RR outcomes, and every compared mean (IR, FMR, PIR, RMSE, each
    RR@) is equal at ``decimals``; with the largest per-pair IR difference and the pairs whose
    outcome changed."""
    rr = sorted({k for p in a["pairs"].values() for k in p if k.startswith("RR@")})
    common = sorted(set(a["pairs"]) & set(b["pairs"]))
    changed = sorted(
        pid for pid in common if any(a["pairs"][pid][k] != b["pairs"][pid][k] for k in rr)
    )
    ir = [abs(a["pairs"][pid]["IR"] - b["pairs"][pid]["IR"]) for pid in common]
    keys = [k for k in (*MEANS_COMPARED, *rr) if k in a["mean"] or k in b["mean"]]

    def same(k: str) -> bool:
        x, y = a["mean"].get(k), b["mean"].get(k)
        if x is None or y is None or x != x or y != y:
            return (x is None or x != x) and (y is None or y != y)
        return round(x, decimals) == round(y, decimals)

    means = {k: {"float32": a["mean"].get(k), "float16": b["mean"].get(k)} for k in keys}
    differ = [k for k in keys if not same(k)]
    return {
        "pairs": len(common),
        "rr_changed_pairs": changed,
        "max_abs_pair_IR_diff": max(ir) if ir else None,
        "means": means,
        "means_differing": differ,
        "decimals": decimals,
        "unchanged": len(common) == len(a["pairs"]) == len(b["pairs"])
        and not changed
        and not differ,
    }


# ------------------------------------------------------------------------- finding and committing


@dataclass
class Committed:
    """A committed stage-2 weight that matches a spec: its file (and sha256) and its record."""

    path: Path
    record: dict[str, Any]

    def relative(self) -> str:
        """The file's repo-relative path (``$MINCD_STAGE2/...`` when the folder is moved
        outside)."""
        return _relative(self.path)

    def trained(self):
        """The harness's :class:`~mincd_bench.bench.running.harness.Trained` of it: the model, the
        original
        training's info (its checkpoint: this file), reused."""
        from mincd_bench.bench.running.harness import Trained, TrainedInfo

        info = dict(self.record["training"])
        info["checkpoint"] = self.relative()
        return Trained(load_weights(self.path), TrainedInfo(**info), reused=True)


def _relative(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(ROOT.resolve()))
    except ValueError:
        return "$MINCD_STAGE2/" + str(Path(path).resolve().relative_to(committed_root().resolve()))


def find_committed(spec) -> tuple[Committed | None, str | None]:
    """``(the committed weight of spec's training, None)`` when one matches (:func:`weight_key`),
    else ``(None, why not)`` (``None``: there is none; text: one exists for another spec). A file
    whose sha256 is not its record's is an InputError (an edited or half-copied file)."""
    from mincd_bench.models.trunk import sha256_file

    path = weights_path(spec)
    record_file = path.with_suffix(".json")
    if (
        spec.method == "oracle"
        or spec.checkpoint
        or not path.is_file()
        or not record_file.is_file()
    ):
        return None, None
    record = json.loads(record_file.read_text())
    differ = key_mismatch(record.get("key", {}), weight_key(spec))
    if differ:
        return None, f"{_relative(path)} was trained with another {', '.join(differ)}"
    if sha256_file(path) != record.get("sha256"):
        raise InputError(
            path, f"expected sha256 {record.get('sha256')} (its record {record_file.name})"
        )
    return Committed(path, record), None


def commit(spec, dtype: str = "auto", progress: bool = True) -> dict[str, Any]:
    """Writes the finished training of ``spec`` (``results/trainings/<train_id>/trained.json``) as
    committed stage-2 weights with their record; returns the record. The chosen checkpoint is tested
    on the spec's test scenes in fp32 and with its floats rounded to fp16 (:func:`compare_tests`);
    ``dtype`` ``auto`` stores fp16 when that left the test unchanged, else fp32; ``float32`` stores
    fp32 without the fp16 test (the record's ``fp16_check`` is None)."""
    from mincd_bench.bench.reporting.records import git_commit, training_dir
    from mincd_bench.bench.running.harness import TrainedInfo, evaluate_on, test_datamodule
    from mincd_bench.methods import method_class

    if dtype not in DTYPES:
        raise InputError("--dtype", f"expected one of {', '.join(DTYPES)}, got {dtype!r}")
    if not (spec.config.get("stage2") or {}).get("enabled"):
        raise InputError(
            "stage2.enabled", "expected a stage-2 run (--stage2 or stage2.enabled=true)"
        )
    done = training_dir(spec) / "trained.json"
    if not done.is_file():
        raise InputError(
            f"training {spec.train_id}",
            "expected a finished training: run it first "
            f"(mincd-bench run --method {spec.method} --stage2 ...)",
        )
    info = TrainedInfo.read(done)
    model = method_class(spec.method).load_from_checkpoint(info.checkpoint, map_location="cpu")
    data, scenes = spec.test_data or spec.data, spec.test
    dm = test_datamodule(model.cfg, data, scenes)
    evaluate_on(model, dm, progress, trainer=spec.config.get("trainer"))
    full = _test_summary(model)
    check = None
    if dtype != "float32":
        half_model = rounded_copy(model)
        evaluate_on(half_model, dm, progress, trainer=spec.config.get("trainer"))
        check = compare_tests(full, _test_summary(half_model))
    chosen = dtype if dtype != "auto" else ("float16" if check["unchanged"] else "float32")
    path = weights_path(spec)
    sha256 = save_weights(path, model, chosen)
    training = portable({**asdict(info), "checkpoint": Path(info.checkpoint).name})
    record = {
        "format": FORMAT,
        "weights": path.name,
        "sha256": sha256,
        "dtype": chosen,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "key": weight_key(spec),
        "method": spec.method,
        "train": list(spec.train),
        "seed": int(spec.seed),
        "profile": spec.profile,
        "overrides": list(spec.overrides),
        "stage2": dict(spec.config.stage2),
        "git_commit": git_commit(),
        "training": training,
        "test": {
            "data": spec.test_data or spec.data
            if not str(data).startswith("/")
            else portable(str(data)),
            "scenes": list(scenes) or "all",
            "pairs": len(full["pairs"]),
            "mean_float32": full["mean"],
        },
        "fp16_check": check,
    }
    atomic_write_text(
        path.with_suffix(".json"), json.dumps(record, indent=1, sort_keys=False) + "\n"
    )
    return record
