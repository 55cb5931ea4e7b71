"""The MATR LightningModule: shared training/validation/test steps that the variants extend.

A variant overrides :meth:`MatrMethod.extra_losses` (its own loss terms, added to MATR's, and
values it only logs: :class:`ExtraLosses`),
if it predicts a pose itself :meth:`MatrMethod.estimate_pose`, and for metrics of its own
:meth:`MatrMethod.pair_metrics` (averaged per scene, then over scenes, into the test results);
everything else is shared.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback
from torch import Tensor

from mincd_bench.config import Config, _wrap, completed
from mincd_bench.data.batch import Batch
from mincd_bench.data.inputs import METHOD_INPUTS, resolve_inputs
from mincd_bench.losses.circle import MatrLoss
from mincd_bench.metrics.correspondences import (
    PairCorrespondences,
    RunCorrespondences,
    ScoreSettings,
    eval_settings,
    gather,
)
from mincd_bench.metrics.extra import ExtraPairMetrics
from mincd_bench.metrics.protocol import RegistrationMetrics
from mincd_bench.metrics.registration import PairMetrics
from mincd_bench.metrics.scoring import ScoringQueue
from mincd_bench.models.matr import Matr, MatrOutput
from mincd_bench.models.pyramid import PyramidTransform, calibrate_neighbor_limits, pyramid_params
from mincd_bench.models.trunk import training_lr
from mincd_bench.optim import FlatAdam, adam


def patch_inlier_ratio(out: MatrOutput, acceptance_overlap: float = 0.3) -> float:
    """Share of predicted patch pairs that are GT patch pairs (NaN without GT or predictions).

    A GT patch pair is one whose min(image overlap, point overlap) > ``acceptance_overlap``, as the
    official ``evaluate_coarse_matching`` counts it (every pair with some overlap would inflate
    PIR).
    """
    gt = out.gt_overlaps
    if gt is None or out.patch_corr_img.numel() == 0:
        return float("nan")
    n_pcd = out.pcd_feats_c.shape[0]
    accepted = torch.minimum(gt.img_overlaps, gt.pcd_overlaps) > acceptance_overlap
    gt_keys = gt.img_indices[accepted] * n_pcd + gt.pcd_indices[accepted]
    keys = out.patch_corr_img * n_pcd + out.patch_corr_pcd
    return float(torch.isin(keys, gt_keys).float().mean())


@dataclass
class ExtraLosses:
    """A variant's own terms (:meth:`MatrMethod.extra_losses`): ``added`` to MATR's training loss,
    in this order, each already weighted; ``logged`` beside them (``train/<name>``), never
    optimised."""

    added: dict[str, Tensor] = field(default_factory=dict)
    logged: dict[str, Tensor] = field(default_factory=dict)
    per_pair: dict[str, list[float]] = field(
        default_factory=dict
    )  # one value per sample, for training_summary only


# the checkpoint's callbacks[...] entry holding the training's per-step rows
STATS_KEY = "TrainingStats"


def _per_epoch(rows: list[dict], key: str) -> list[float | None]:
    """Mean of ``key`` over each epoch's rows (finite values only; None for an epoch without
    one)."""
    epochs = sorted({int(r["epoch"]) for r in rows})
    out = []
    for e in epochs:
        vals = [
            float(r[key]) for r in rows if int(r["epoch"]) == e and key in r and np.isfinite(r[key])
        ]
        out.append(float(np.mean(vals)) if vals else None)
    return out


def distribution(values: list[float]) -> dict[str, float | int | None]:
    """``{"n", "mean", "min", "q05", "q25", "q50", "q75", "q95", "max"}`` of the finite
    ``values``."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"n": 0, "mean": None}
    q = np.quantile(v, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "min": float(v.min()),
        "q05": float(q[0]),
        "q25": float(q[1]),
        "q50": float(q[2]),
        "q75": float(q[3]),
        "q95": float(q[4]),
        "max": float(v.max()),
    }


class TrainingStats(Callback):
    """Keeps one row per training step (:meth:`MatrMethod.step_row`: the epoch, the step, every
    scalar loss term and the method's per-pair values), in its checkpoint state, so a resumed
    training keeps the rows of before; the run record's ``training_stats`` is the method's
    :meth:`MatrMethod.training_summary` of them (read from ``last.ckpt``, :func:`training_rows`)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    @property
    def state_key(self) -> str:
        return STATS_KEY

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        row = getattr(pl_module, "_step_row", None)
        if row is not None:
            self.rows.append(row)
            pl_module._step_row = None

    def state_dict(self) -> dict[str, Any]:
        return {"rows": list(self.rows)}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.rows = list(state_dict.get("rows", []))


def training_rows(checkpoint: Path) -> list[dict]:
    """The per-step rows a training's checkpoint holds (:class:`TrainingStats`); [] when it has
    none."""
    blob = torch.load(checkpoint, map_location="cpu", weights_only=True)
    return list(blob.get("callbacks", {}).get(STATS_KEY, {}).get("rows", []))


# subtracted from the selection score of an epoch before the method's own losses are on
INELIGIBLE_OFFSET = 10.0


def selection_score(mean: dict[str, float], rr_key: str, eligible: bool = True) -> float:
    """The best-checkpoint criterion: validation RR, ties broken by IR, then by PIR.

    ``RR + 1e-3 IR + 1e-6 PIR`` (NaN counts 0): lexicographic while the validation split has fewer
    than 1000 pairs (one pair more registered outweighs any IR). Without the tie-break, a run whose
    RR stays 0 would keep its first epoch as "best" (ModelCheckpoint keeps only strict
    improvements). An epoch that is not ``eligible`` (trained before the method's own losses were
    on, see :meth:`MatrMethod.own_losses_from`) scores ``INELIGIBLE_OFFSET`` (10) less, below every
    eligible epoch (scores lie in [0, 1.0011]), so such an epoch is the best only when no epoch is
    eligible.
    """

    def value(key: str) -> float:
        v = float(mean.get(key, 0.0))
        return v if v == v else 0.0

    return (
        value(rr_key)
        + 1e-3 * value("IR")
        + 1e-6 * value("PIR")
        - (0.0 if eligible else INELIGIBLE_OFFSET)
    )


class MatrMethod(L.LightningModule):
    """2D3D-MATR trained with its coarse + fine circle losses.

    Args:
        cfg: the full config (a dict; stored in the checkpoint).
        neighbor_limits: KPConv neighbour limits per level (calibrated by :meth:`prepare`).
        train_scenes: recorded in the checkpoint for provenance.
    """

    method_key = "matr"
    # validation/test: RANSAC-PnP scoring in a worker thread beside the next batch's forward (the
    # same values)
    overlap_scoring = True

    def __init__(
        self,
        cfg: dict,
        neighbor_limits: list[int] | None = None,
        train_scenes: tuple[str, ...] = (),
    ):
        super().__init__()
        plain = json.loads(json.dumps(cfg))  # plain types: checkpoints load with weights_only=True
        if (
            isinstance(plain.get("model"), dict)
            and "inputs" not in plain["model"]
            and self.method_key in METHOD_INPUTS
        ):
            plain["model"]["inputs"] = (
                "matr"  # a config saved before model.inputs: every method read MATR's inputs
            )
        plain = resolve_inputs(
            completed(plain), self.method_key
        )  # model.inputs: null -> the method's
        self.save_hyperparameters(
            {
                "cfg": plain,
                "neighbor_limits": neighbor_limits,
                "train_scenes": list(train_scenes),
                "method_key": self.method_key,
            }
        )
        self.cfg: Config = _wrap(plain)
        self.model = Matr(self.cfg)
        self.matr_loss = MatrLoss(self.cfg)
        self.val_metric: RegistrationMetrics | None = None
        self.test_metric: RegistrationMetrics | None = None
        self.val_extra = ExtraPairMetrics([])
        self.test_extra = ExtraPairMetrics([])
        self._test_scenes: list[str] = []
        self._test_pairs: list[
            PairCorrespondences
        ] = []  # what the test scored, per pair (correspondences.npz)
        self._skipped_steps = 0

    # ------------------------------------------------------------ data hooks
    def prepare(self, datamodule, cache_dir: Path | None = None) -> None:
        """Calibrates the neighbour limits on the train clouds (cached per dataset and
        parameters)."""
        if self.hparams.neighbor_limits:
            return
        stages, voxel, radius = pyramid_params(self.cfg.model.point)
        ids = "\n".join(sorted(p.pair_id for p in datamodule.datasets["train"].pairs))
        fingerprint = (
            f"{datamodule.resolved.name}:{self.cfg.data.max_points}"
            f":{hashlib.sha256(ids.encode()).hexdigest()[:16]}"
        )
        cache = Path(cache_dir) / "neighbor_limits.json" if cache_dir is not None else None
        limits = calibrate_neighbor_limits(
            datamodule.iter_train_clouds(),
            stages,
            voxel,
            radius,
            float(self.cfg.model.point.neighbor_percentile),
            cache,
            fingerprint=fingerprint,
        )
        self.hparams.neighbor_limits = limits
        self.hparams.train_scenes = sorted({p.scene for p in datamodule.datasets["train"].pairs})

    def sample_transform(self) -> PyramidTransform:
        if not self.hparams.neighbor_limits:
            raise RuntimeError("neighbour limits not calibrated: call prepare(datamodule) first")
        return PyramidTransform.from_config(
            self.cfg.model.point, list(self.hparams.neighbor_limits)
        )

    # ------------------------------------------------------------ variant hooks
    def num_epochs(self) -> int:
        """Training epochs (MinCD-Net trains longer: its schedule overrides this)."""
        return int(self.cfg.train.epochs)

    def own_losses_from(self) -> int:
        """First epoch (0-based) trained with every one of the method's own loss terms on; the best
        checkpoint is chosen among this epoch and later ones. MATR: 0 (its losses are always on)."""
        return 0

    def own_losses_name(self) -> str:
        """What :meth:`own_losses_from` waits for, in words (for the run record)."""
        return "MATR's circle losses"

    def extra_losses(self, outputs: list[MatrOutput], batch: Batch) -> ExtraLosses:
        """A variant's own loss terms and logged values; MATR has none."""
        return ExtraLosses()

    def estimate_pose(self, out: MatrOutput, batch: Batch, i: int) -> np.ndarray | None:
        """A pose ``(4, 4)`` predicted by the method itself; None = RANSAC-PnP (the protocol)."""
        return None

    def pair_metrics(self, out: MatrOutput, batch: Batch, i: int) -> dict[str, float]:
        """A variant's own metrics of pair ``i`` (NaN = undefined for this pair); MATR has none."""
        return {}

    def training_summary(self, rows: list[dict]) -> dict[str, Any]:
        """The run record's ``training_stats`` from the per-step rows (:class:`TrainingStats`): the
        step count, the first epoch with the method's own losses on, and per-epoch means of every
        scalar term (``curves``). A variant adds its own keys (MinCD-Net: its terms' non-zero
        shares)."""
        scalars = sorted(
            {
                k
                for r in rows
                for k, v in r.items()
                if isinstance(v, float) and k not in ("epoch", "step")
            }
        )
        return {
            "steps": len(rows),
            "own_losses_from_epoch": self.own_losses_from(),
            "curves": {
                "epoch": sorted({int(r["epoch"]) for r in rows}),
                **{k: _per_epoch(rows, k) for k in scalars},
            },
        }

    def configure_callbacks(self) -> list[Callback]:
        """:class:`TrainingStats`: the rows behind :meth:`training_summary`."""
        return [TrainingStats()]

    # ------------------------------------------------------------ steps
    def forward(self, batch: Batch) -> list[MatrOutput]:
        return self.model(batch)

    def compute_losses(self, outputs: list[MatrOutput], batch: Batch) -> dict[str, Tensor]:
        """MATR's ``loss`` (+ the variant's added terms), each term, and the variant's logged
        values, by name."""
        losses = self.matr_loss(outputs, batch)
        extra = self.extra_losses(outputs, batch)
        self._last_per_pair = extra.per_pair
        if extra.added:
            losses["loss"] = losses["loss"] + sum(extra.added.values())
        return {**losses, **extra.added, **extra.logged}

    def training_step(self, batch: Batch, batch_idx: int) -> Tensor | None:
        losses = self.compute_losses(self(batch), batch)
        self._step_row = self.step_row(losses)
        if not torch.isfinite(losses["loss"]):  # one bad sample must not poison the weights
            self._skipped_steps += 1
            self.log(
                "train/skipped_steps",
                float(self._skipped_steps),
                on_step=True,
                batch_size=batch.size,
            )
            return None  # Lightning skips backward and the optimizer step
        self.log_dict(
            {f"train/{k}": v.detach() for k, v in losses.items()},
            batch_size=batch.size,
            prog_bar=False,
            on_step=True,
            on_epoch=True,
            sync_dist=True,
        )  # DDP: mean over ranks
        self.log(
            "loss", losses["loss"].detach(), prog_bar=True, batch_size=batch.size, logger=False
        )
        return losses["loss"]

    def step_row(self, losses: dict[str, Tensor]) -> dict:
        """What :class:`TrainingStats` keeps of this step: epoch, step, each scalar term (float) and
        the variant's per-pair values (``pair/<name>``: a list, one per sample)."""
        row: dict = {"epoch": int(self.current_epoch), "step": int(self.global_step)}
        row.update({k: float(v.detach()) for k, v in losses.items() if v.numel() == 1})
        row.update(
            {
                f"pair/{k}": [float(x) for x in v]
                for k, v in getattr(self, "_last_per_pair", {}).items()
            }
        )
        return row

    def on_before_optimizer_step(self, optimizer) -> None:
        """A finite loss can still give non-finite gradients (an implicit-function backward at a
        degenerate optimum): then this step's gradients are zeroed (Adam's moments still move the
        weights a little) and the step is counted as skipped."""
        optimizer = getattr(optimizer, "_optimizer", optimizer)  # a LightningOptimizer's
        grads = (
            optimizer.flat_grads()
            if isinstance(optimizer, FlatAdam)
            else [p.grad for p in self.parameters() if p.grad is not None]
        )
        # a finite L2 norm (one fused call) proves every entry finite; only a non-finite norm, which
        # an overflowing sum of squares can also give, is checked entry by entry (cpu profile: ~2 ms
        # a step instead of ~11-13 ms for one isfinite per parameter tensor, measured idle)
        if (
            grads
            and not bool(torch.isfinite(torch.stack(torch._foreach_norm(grads))).all())
            and not all(torch.isfinite(g).all() for g in grads)
        ):
            for g in grads:
                g.zero_()
            self._skipped_steps += 1
            self.log("train/skipped_steps", float(self._skipped_steps), on_step=True)

    def _evaluate(
        self,
        batch: Batch,
        metric: RegistrationMetrics,
        extra: ExtraPairMetrics | None = None,
        keep: list[PairCorrespondences] | None = None,
        queue: ScoringQueue | None = None,
    ) -> list[PairMetrics] | None:
        """Scores every pair of the batch (protocol, DESIGN 7) into ``metric``; ``keep`` gets what
        each pair was scored from (the test saves it beside the record, for ``rescore``). With a
        ``queue`` the scoring (RANSAC-PnP) runs in its worker while the caller goes on to the next
        batch, and the pairs are counted when the queue drains (returns None); the same values."""
        ev = self.cfg.eval
        settings = ScoreSettings.from_eval(ev)
        outputs = self(batch)
        pairs, values = [], []
        for i, out in enumerate(outputs):
            pairs.append(
                PairCorrespondences.capture(
                    out.corr_points,
                    out.corr_pixels,
                    out.corr_scores.detach(),
                    batch.points[i],
                    batch.depth[i],
                    batch.image_u8[i],
                    batch.intrinsics[i],
                    batch.cloud_to_camera[i],
                    pair_id=batch.pair_id[i],
                    scene=batch.scene[i],
                    dataset=batch.dataset[i],
                    pir=patch_inlier_ratio(out, ev.pir_acceptance_overlap),
                    own_pose=self.estimate_pose(out, batch, i),
                )
            )
            values.append(self.pair_metrics(out, batch, i))

        def finish(scored: list[PairMetrics]) -> list[PairMetrics]:
            for pair, pm, v in zip(pairs, scored, values, strict=False):
                if keep is not None:
                    keep.append(pair)
                metric.update(pm)
                if v and extra is not None:
                    extra.update(pm.scene, v, pm.pair_id)
            return scored

        if queue is None:
            return finish([pair.score(settings) for pair in pairs])
        queue.submit(pairs, settings, finish)
        return None

    def _scoring(self) -> ScoringQueue | None:
        """The queue that scores validation/test pairs beside the next forward (None: in the
        step)."""
        if not self.overlap_scoring:
            return None
        if getattr(self, "_scoring_queue", None) is None:
            self._scoring_queue = ScoringQueue()
        return self._scoring_queue

    def _close_scoring(self) -> None:
        queue, self._scoring_queue = getattr(self, "_scoring_queue", None), None
        if queue is not None:
            queue.close()

    def on_validation_epoch_start(self) -> None:
        scenes = sorted({p.scene for p in self.trainer.datamodule.datasets["val"].pairs})
        self.val_metric = RegistrationMetrics(
            scenes, self.cfg.eval.fmr_threshold, tuple(self.cfg.eval.rr_thresholds)
        ).to(self.device)
        self.val_extra = ExtraPairMetrics(scenes).to(self.device)

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        self._evaluate(batch, self.val_metric, self.val_extra, queue=self._scoring())

    def on_validation_epoch_end(self) -> None:
        """Logs the validation means; under DDP the metrics sync first, so every rank logs (and its
        checkpoint callback compares) the same ``val/selection``."""
        self._close_scoring()  # the last batch's pairs counted
        mean = self.val_metric.compute()[1] if self.val_metric is not None else {}
        rr = f"RR@{self.cfg.eval.rr_thresholds[0]:g}"
        mean.setdefault(rr, 0.0)
        eligible = self.current_epoch >= self.own_losses_from()
        mean["selection"] = selection_score(
            mean, rr, eligible
        )  # the checkpoint monitor must always exist
        mean["selection_eligible"] = float(eligible)
        if len(self.val_extra):
            mean.update(self.val_extra.compute()[1])
        self.log_dict(
            {f"val/{k}": float(v) for k, v in mean.items() if k != "pairs" and v == v},
            prog_bar=False,
            sync_dist=True,
        )  # equal on every rank already: the mean changes nothing, silences Lightning

    def set_test_scenes(self, scenes: list[str]) -> None:
        self._test_scenes = list(scenes)

    def on_test_epoch_start(self) -> None:
        scenes = self._test_scenes or sorted(
            {p.scene for p in self.trainer.datamodule.datasets["test"].pairs}
        )
        self.test_metric = RegistrationMetrics(
            scenes, self.cfg.eval.fmr_threshold, tuple(self.cfg.eval.rr_thresholds)
        ).to(self.device)
        self.test_extra = ExtraPairMetrics(scenes).to(self.device)
        self._test_pairs = []

    def test_step(self, batch: Batch, batch_idx: int) -> None:
        self._evaluate(
            batch, self.test_metric, self.test_extra, keep=self._test_pairs, queue=self._scoring()
        )

    def on_test_epoch_end(self) -> None:
        # the last batch's pairs counted before test_results / test_correspondences
        self._close_scoring()

    def test_correspondences(self) -> RunCorrespondences:
        """What the last test scored, per pair, each pair once in the order the test metric counted
        them (under DDP every rank's, gathered: call it on every rank, as :meth:`test_results`)."""
        return RunCorrespondences(
            gather(self._test_pairs),
            {"method": self.method_key, "eval": eval_settings(self.cfg.eval)},
        )

    def test_results(self) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
        if self.test_metric is None:
            raise RuntimeError("no test results: run trainer.test first")
        per_scene, mean = self.test_metric.compute()
        if len(self.test_extra):
            extra_scene, extra_mean = self.test_extra.compute()
            for scene, values in per_scene.items():
                values.update(extra_scene.get(scene, {}))
            mean.update(extra_mean)
        return per_scene, mean

    def own_parameters(self) -> list[torch.nn.Parameter]:
        """The parameters of a variant's own modules (outside MATR: a trunk never holds them)."""
        matr = {id(p) for p in self.model.parameters()}
        return [p for p in self.parameters() if id(p) not in matr]

    def configure_optimizers(self) -> Any:
        """Adam on MATR's weights at :func:`training_lr` (``train.trunk_lr`` when they come from a
        trunk) and on a variant's own modules, which start fresh, at ``train.lr``; one group when
        the two lrs are the same (every training from scratch)."""
        t = self.cfg.train
        own = self.own_parameters()
        lr, own_lr = training_lr(self.cfg), float(t.lr)
        groups = (
            [{"params": list(self.parameters()), "lr": lr}]
            if lr == own_lr or not own
            else [
                {"params": list(self.model.parameters()), "lr": lr},
                {"params": own, "lr": own_lr},
            ]
        )
        # fused kernel over flat buffers (mincd_bench.optim); per-tensor under data parallelism,
        # whose reducer owns the gradients' storage
        trainer = self._trainer
        opt = adam(
            groups,
            lr=lr,
            weight_decay=float(t.weight_decay),
            flat=trainer is None or trainer.world_size == 1,
        )
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=float(t.lr_gamma))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}
