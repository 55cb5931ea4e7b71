"""bench/running/harness.py: Ctrl-C inside Lightning reaches the CLI as a KeyboardInterrupt; one
line per
validation."""

from __future__ import annotations

import hashlib

import lightning as L
import pytest
import torch

from mincd_bench.bench.running.harness import ctrl_c_propagates


class _Interrupted(L.LightningModule):
    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(1, 1)

    def training_step(self, batch, batch_idx):
        raise KeyboardInterrupt

    def train_dataloader(self):
        return torch.utils.data.DataLoader(torch.zeros(4, 1), batch_size=2)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_ctrl_c_inside_fit_is_a_keyboard_interrupt(tmp_path):
    trainer = L.Trainer(
        max_epochs=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=str(tmp_path),
        accelerator="cpu",
    )
    with pytest.raises(KeyboardInterrupt), ctrl_c_propagates(trainer):
        trainer.fit(_Interrupted())  # Lightning itself: sys.exit(1)
    assert trainer.interrupted


def test_one_line_per_validation_epoch(capsys):
    from types import SimpleNamespace

    from mincd_bench.bench.running.harness import ValidationLine
    from mincd_bench.config import load_config

    module = SimpleNamespace(cfg=load_config("smoke"))
    checkpoint = SimpleNamespace(best_model_score=torch.tensor(0.25))
    trainer = SimpleNamespace(
        sanity_checking=False,
        current_epoch=2,
        max_epochs=20,
        checkpoint_callback=checkpoint,
        callback_metrics={
            "val/RR@0.05": torch.tensor(0.5),
            "val/IR": torch.tensor(0.3125),
            "val/selection": torch.tensor(0.5003),
        },
    )
    ValidationLine().on_validation_end(trainer, module)
    checkpoint.best_model_score = torch.tensor(0.6)
    trainer.current_epoch = 3
    ValidationLine().on_validation_end(trainer, module)
    # a warm-up epoch (before the method's own losses) is never the new best, whatever its score
    checkpoint.best_model_score = None
    trainer.current_epoch = 0
    trainer.callback_metrics.update(
        {"val/selection": torch.tensor(-1.5), "val/selection_eligible": torch.tensor(0.0)}
    )
    ValidationLine().on_validation_end(trainer, module)
    assert capsys.readouterr().out.splitlines() == [
        "epoch 3/20: validation RR@0.05 0.500, IR 0.312, PIR — (new best)",
        "epoch 4/20: validation RR@0.05 0.500, IR 0.312, PIR —",
        "epoch 1/20: validation RR@0.05 0.500, IR 0.312, PIR — (before the method's own losses: "
        "not eligible as best)",
    ]


def test_the_progress_bar_counts_epochs_from_one_of_n():
    from types import SimpleNamespace

    from mincd_bench.bench.running.harness import ProgressBar

    bar = ProgressBar()
    bar._trainer = SimpleNamespace(max_epochs=16)
    assert bar._get_train_description(7).strip() == "Epoch 8/16"


def test_the_start_line_names_the_init_and_the_lr_in_use(tmp_path):
    from mincd_bench.bench.running.harness import start_line
    from mincd_bench.config import load_config

    trunk = tmp_path / "t.pt"
    trunk.write_bytes(b"not read here")
    sha = hashlib.sha256(b"not read here").hexdigest()
    assert start_line(load_config("cpu", [f"train.init={trunk}"]), sha) == (
        f"training from the trunk {trunk} (sha256 {sha[:12]}) at lr 1e-05 (train.trunk_lr)"
    )
    assert start_line(
        load_config("cpu", [f"train.init={trunk}", "train.trunk_lr=null", "stage2.enabled=false"]),
        sha,
    ) == (f"training from the trunk {trunk} (sha256 {sha[:12]}) at lr 0.0001 (train.lr)")
    assert (
        start_line(load_config("cpu", ["train.init=scratch"]))
        == "training from scratch at lr 0.0001 (train.lr)"
    )
    assert start_line(load_config("cpu", [f"train.init={trunk}"]), sha, own_modules=True) == (
        f"training from the trunk {trunk} (sha256 {sha[:12]}) at lr 1e-05 (train.trunk_lr), the "
        f"method's own modules from scratch at lr 0.0001 (train.lr)"
    )
    assert start_line(load_config("cpu", ["train.init=scratch"]), own_modules=True) == (
        "training from scratch at lr 0.0001 (train.lr)"
    )
