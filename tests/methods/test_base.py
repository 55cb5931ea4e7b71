"""MATR through Lightning on the smoke profile: train + test, determinism, resume, eval of a
checkpoint."""

import hashlib
import json
import math

import pytest

from mincd_bench.bench.reporting.records import RunSpec, find_record, training_dir
from mincd_bench.bench.running.execute import evaluate_checkpoint, train_and_test
from tests.bench.test_trainer_settings import CPU_ONE


def _spec(data, seed=0, epochs=1):
    return RunSpec(
        "matr",
        ("chess",),
        (),
        data=str(data),
        profile="smoke",
        seed=seed,
        overrides=(f"train.epochs={epochs}",),
    )


def test_matr_smoke_train_test_deterministic_resume_and_eval(
    tiny_prepared, results_dir, tmp_path, monkeypatch
):
    from mincd_bench.data.datamodule import I2PDataModule

    modules, init = [], I2PDataModule.__init__
    monkeypatch.setattr(
        I2PDataModule, "__init__", lambda self, *a, **k: (modules.append(k), init(self, *a, **k))[1]
    )
    spec = _spec(tiny_prepared)
    rec = train_and_test(spec, training_dir(spec), progress=False)
    assert [m["splits"] for m in modules] == [("train", "test")]  # one DataModule trains and tests
    assert sorted(rec.metrics) == ["chess", "office"]  # every test scene of the dataset
    for scene in rec.metrics.values():
        assert scene["pairs"] == 2  # smoke: test_max_pairs per scene
        assert 0.0 <= scene["IR"] <= 1.0 and 0.0 <= scene["RR@0.05"] <= 1.0
    assert rec.counts.train_steps == 2  # smoke: 2 steps per epoch, 1 epoch
    ckpts = training_dir(spec) / "checkpoints"
    assert (ckpts / "last.ckpt").is_file() and (ckpts / "best.ckpt").is_file()
    assert json.loads(json.dumps(rec.config))["data"]["image_size"] == [48, 64]
    assert rec.trainer == {"fit": CPU_ONE, "test": CPU_ONE}  # the resolved settings of each stage
    assert rec.data["init"] == {
        "from": "scratch",
        "sha256": None,
        "lr": 1e-4,
    }  # smoke: from scratch at train.lr
    assert rec.data["inputs"] == {
        "model": "matr",
        "image_normals": "none",
        "line": "inputs matr (grey image minus its mean, constant-one point features)",
    }

    # same seed, another folder: the same numbers
    again = train_and_test(spec, tmp_path / "again", progress=False)
    assert json.dumps(again.metrics, sort_keys=True) == json.dumps(rec.metrics, sort_keys=True)

    # a finished training is reused by a run that only tests elsewhere (one scene here)
    other = RunSpec(
        "matr",
        ("chess",),
        ("office",),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("train.epochs=1",),
    )
    assert other.train_id == spec.train_id and other.run_id != spec.run_id
    modules.clear()
    reused = train_and_test(other, training_dir(other), progress=False)
    assert [m["splits"] for m in modules] == [("test",)]  # a reused training reads no train data
    assert reused.training_reused and sorted(reused.metrics) == ["office"]
    assert json.dumps(reused.metrics["office"]) == json.dumps(rec.metrics["office"])  # NaN-aware

    # resume: an interrupted training (no trained.json) continues from last.ckpt: 2 more steps, not
    # 4
    (training_dir(spec) / "trained.json").unlink()
    longer = _spec(tiny_prepared, epochs=2)
    resumed = train_and_test(longer, training_dir(spec), progress=False)
    assert resumed.counts.train_steps == 4 and not resumed.training_reused

    # a saved checkpoint tests to the same metrics as its run
    evaluated = evaluate_checkpoint(ckpts / "last.ckpt", data=str(tiny_prepared), progress=False)
    assert evaluated.spec.method == "matr" and evaluated.spec.train == ("chess",)
    assert evaluated.trainer == {"test": CPU_ONE}
    for scene, vals in resumed.metrics.items():
        for key in ("IR", "RR@0.05", "pairs"):
            a, b = vals[key], evaluated.metrics[scene][key]
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b)

    # test-time overrides reach the modules built from the config (they were applied after building)
    import mincd_bench.bench.running.harness as harness

    built, evaluate_on = [], harness.evaluate_on
    monkeypatch.setattr(
        harness,
        "evaluate_on",
        lambda model, *a, **k: (built.append(model), evaluate_on(model, *a, **k))[1],
    )
    evaluate_checkpoint(
        ckpts / "last.ckpt",
        data=str(tiny_prepared),
        progress=False,
        overrides=["model.matching.fine_threshold=0.625", "model.matching.coarse_topk=2"],
    )
    assert (built[0].model.fine_thr, built[0].model.coarse_k) == (0.625, 2)
    assert (
        built[0].cfg.model.matching.fine_threshold,
        built[0].cfg.model.matching.coarse_topk,
    ) == (0.625, 2)

    # eval --checkpoint writes a record like every other run, named by the checkpoint's sha256
    from mincd_bench.cli import main

    sha = hashlib.sha256((ckpts / "last.ckpt").read_bytes()).hexdigest()[:16]
    assert evaluated.spec.checkpoint == sha and evaluated.run_id not in (spec.run_id, longer.run_id)
    assert (
        main(["eval", "--checkpoint", str(ckpts / "last.ckpt"), "--data", str(tiny_prepared)]) == 0
    )
    written = find_record(evaluated.spec)
    assert written.spec.checkpoint == sha and written.checkpoint == str(ckpts / "last.ckpt")
    assert json.dumps(written.metrics, sort_keys=True) == json.dumps(
        evaluated.metrics, sort_keys=True
    )


def test_non_finite_loss_or_gradient_skips_the_step(tiny_prepared, results_dir, monkeypatch):
    import torch

    from mincd_bench.methods.base import ExtraLosses, MatrMethod

    class Poisoned(MatrMethod):
        """NaN loss on the first step, NaN gradient (finite loss) on the second."""

        def extra_losses(self, outputs, batch):
            feats = outputs[0].pcd_feats_f
            if self.global_step == 0:
                return ExtraLosses(added={"poison_loss": feats.sum() * float("nan")})
            if self.global_step == 1:
                return ExtraLosses(
                    added={"poison_loss": torch.sqrt(feats.sum() * 0)}
                )  # d sqrt(x)/dx at 0 = inf
            return ExtraLosses()

    from mincd_bench.bench.running import harness

    monkeypatch.setattr(harness, "method_class", lambda key: Poisoned)
    spec = RunSpec(
        "matr",
        ("chess",),
        (),
        data=str(tiny_prepared),
        profile="smoke",
        overrides=("train.epochs=2",),
    )
    trained = harness.train(spec, spec.config, training_dir(spec), progress=False)
    assert all(torch.isfinite(p).all() for p in trained.model.parameters())
    assert trained.info.train_steps >= 3


@pytest.mark.parametrize(
    "poison, skipped",
    [(None, 0), (float("inf"), 1), (float("-inf"), 1), (float("nan"), 1), (3.0e38, 0)],
)  # finite, but its square overflows the norm
@pytest.mark.parametrize("flat", [False, True])  # the gradients as tensors, or a FlatAdam's views
def test_one_non_finite_gradient_entry_zeroes_the_step(poison, skipped, flat):
    import torch

    from mincd_bench.config import load_config
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.optim import FlatAdam

    m = MatrMethod(load_config("smoke").to_dict())
    m.log = lambda *a, **k: None  # no Trainer attached
    opt = FlatAdam(m.parameters(), lr=1e-4) if flat else None
    params = list(m.parameters())
    for i, p in enumerate(params):
        p.grad = torch.full_like(p, 0.5 + i)
    if poison is not None:
        params[7].grad.view(-1)[-1] = poison  # a single entry of one tensor among ~hundreds
    before = [p.grad.clone() for p in params]
    m.on_before_optimizer_step(opt)
    assert m._skipped_steps == skipped
    expected = [torch.zeros_like(g) if skipped else g for g in before]
    assert all(torch.equal(p.grad, e) for p, e in zip(params, expected, strict=False))


def test_a_config_saved_before_the_later_keys_builds_the_same_model():
    from mincd_bench.config import identity, load_config
    from mincd_bench.methods.base import MatrMethod

    old = identity(
        load_config("smoke")
    )  # a checkpoint's config from before data.max_depth / dropout were in paper.yaml
    assert "max_depth" not in old["data"] and "dropout" not in old["model"]["transformer"]
    m = MatrMethod(old)
    assert m.cfg.data.max_depth == 6.0 and m.cfg.model.transformer.dropout == 0.0
    whole = load_config(
        "smoke"
    ).to_dict()  # what its own checkpoint saves, but for what never names a run:
    whole.pop("stage2")  # a stage-2 section that is off
    whole["train"]["checkpoint_every_steps"] = None  # how often a training saves
    assert m.hparams.cfg == whole


def test_selection_score_breaks_rr_ties_by_ir_then_pir():
    from mincd_bench.methods.base import selection_score

    rr = "RR@0.05"
    none = {rr: 0.0, "IR": 0.0, "PIR": 0.0}
    assert selection_score({rr: 0.0, "IR": 0.02, "PIR": 0.1}, rr) > selection_score(none, rr)
    assert selection_score({rr: 0.0, "IR": 0.02, "PIR": 0.3}, rr) > selection_score(
        {rr: 0.0, "IR": 0.02, "PIR": 0.1}, rr
    )
    # one more registered pair of 999 outweighs any IR / PIR
    assert selection_score({rr: 1 / 999, "IR": 0.0, "PIR": 0.0}, rr) > selection_score(
        {rr: 0.0, "IR": 1.0, "PIR": 1.0}, rr
    )
    assert selection_score({rr: 0.5, "IR": float("nan")}, rr) == 0.5
    # an epoch before the method's own losses are on ranks below every eligible one
    assert (
        selection_score({rr: 1.0, "IR": 1.0, "PIR": 1.0}, rr, eligible=False)
        == 1.0 + 1e-3 + 1e-6 - 10.0
    )
    assert selection_score({rr: 1.0, "IR": 1.0, "PIR": 1.0}, rr, eligible=False) < selection_score(
        none, rr
    )


def test_own_losses_start_epoch_of_each_method():
    from mincd_bench.config import load_config
    from mincd_bench.methods import method_class

    starts = {}
    for method in ("matr", "diffpnp", "bpnp", "mincd"):
        cfg = load_config("smoke", ["train.epochs=4", "diffpnp.start_epoch=3"]).to_dict()
        starts[method] = (
            method_class(method)(cfg).own_losses_from(),
            method_class(method)(cfg).num_epochs(),
        )
    # MinCD: 8 epochs (2 x 4), warm-up 0.5 -> 4; BPnPNet: floor(0.5 x 4) = 2; Diff. PnP: start_epoch
    assert starts == {"matr": (0, 4), "diffpnp": (3, 4), "bpnp": (2, 4), "mincd": (4, 8)}


def test_pir_counts_only_gt_patch_pairs_with_min_overlap_above_acceptance():
    from types import SimpleNamespace

    import torch

    from mincd_bench.methods.base import patch_inlier_ratio
    from mincd_bench.models.image_patches import PatchOverlaps

    gt = PatchOverlaps(
        img_indices=torch.tensor([0, 1, 2]),
        pcd_indices=torch.tensor([0, 1, 2]),
        img_overlaps=torch.tensor([0.5, 0.2, 0.9]),
        pcd_overlaps=torch.tensor([0.6, 0.9, 0.31]),
    )
    out = SimpleNamespace(
        gt_overlaps=gt,
        pcd_feats_c=torch.zeros(3, 4),
        patch_corr_img=torch.tensor([0, 1, 2, 0]),
        patch_corr_pcd=torch.tensor([0, 1, 2, 2]),
    )
    # pairs 0 and 2 are accepted (min overlap 0.5, 0.31 > 0.3); pair 1 (min 0.2) is not; (0, 2) is
    # no GT pair
    assert patch_inlier_ratio(out, 0.3) == pytest.approx(0.5)
    assert patch_inlier_ratio(out, 0.0) == pytest.approx(
        0.75
    )  # every pair with some overlap (the old rule)


def test_set_reaches_a_key_the_checkpoint_was_saved_without(tmp_path):
    """A checkpoint saved before ``data.max_depth`` was a config key (its config lacks it): before,
    ``eval --checkpoint ... --set data.max_depth=4`` was "no config key"; now the key is filled in
    at the value the checkpoint ran with and the override applies."""
    import json

    import torch

    from mincd_bench.bench.running.execute import load_checkpoint_run
    from mincd_bench.config import identity, load_config
    from mincd_bench.methods.base import MatrMethod

    cfg = load_config("smoke")
    saved = json.loads(json.dumps(identity(cfg)))  # plain types, as a checkpoint holds them
    assert "max_depth" not in saved["data"]
    model = MatrMethod(cfg, neighbor_limits=[4, 4, 4, 4])
    ckpt = tmp_path / "old.ckpt"
    torch.save(
        {
            "state_dict": model.state_dict(),
            "hyper_parameters": {
                "cfg": saved,
                "neighbor_limits": [4, 4, 4, 4],
                "method_key": "matr",
            },
        },
        ckpt,
    )
    assert (
        load_checkpoint_run(ckpt, overrides=("data.max_depth=4.0",)).model.cfg.data.max_depth == 4.0
    )
    assert load_checkpoint_run(ckpt).model.cfg.data.max_depth == 6.0


@pytest.mark.parametrize("method", ["matr", "mincd"])
def test_the_optimiser_trains_the_trunk_at_trunk_lr_and_own_modules_at_lr(method):
    """From a trunk (train.init not scratch), MATR's weights start at train.trunk_lr and a variant's
    own modules (MinCD-Net's pose head: no trunk holds it) at train.lr; from scratch one group."""
    from mincd_bench.config import load_config
    from mincd_bench.methods import method_class

    cls = method_class(method)
    model = cls(load_config("smoke", ["train.init=any.pt", "train.trunk_lr=3e-5"]))
    opt = model.configure_optimizers()["optimizer"]
    groups, views = opt.param_groups, opt.views  # a FlatAdam: one buffer per group, its tensors
    matr = [id(p) for p in model.model.parameters()]
    if method == "matr":
        assert [(g["lr"], g["initial_lr"]) for g in groups] == [(3e-5, 3e-5)]
        assert [id(p) for p in views[0]] == matr
    else:
        assert [(g["lr"], g["initial_lr"]) for g in groups] == [(3e-5, 3e-5), (1e-4, 1e-4)]
        assert [id(p) for p in views[0]] == matr
        assert [id(p) for p in views[1]] == [id(p) for p in model.pose_head.parameters()]
    assert [g["params"][0].numel() for g in groups] == [sum(p.numel() for p in v) for v in views]
    scratch = cls(load_config("smoke", ["train.trunk_lr=3e-5"]))  # smoke: train.init scratch
    opt = scratch.configure_optimizers()["optimizer"]
    assert [g["lr"] for g in opt.param_groups] == [1e-4]
    assert [id(p) for p in opt.views[0]] == [id(p) for p in scratch.parameters()]
