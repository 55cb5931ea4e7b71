"""methods/train.py: Ctrl-C inside Lightning reaches the CLI as a KeyboardInterrupt."""

from __future__ import annotations

import lightning as L
import pytest
import torch

from mincd_bench.methods.train import ctrl_c_propagates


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
    trainer = L.Trainer(max_epochs=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=str(tmp_path), accelerator="cpu")
    with pytest.raises(KeyboardInterrupt):
        with ctrl_c_propagates(trainer):
            trainer.fit(_Interrupted())  # Lightning itself: sys.exit(1)
    assert trainer.interrupted
