"""The run's one DataModule: its splits, their datasets and their seeds."""

import numpy as np

from mincd_bench.config import load_config
from mincd_bench.data.datamodule import I2PDataModule


def _points(dm: I2PDataModule, split: str) -> list[np.ndarray]:
    return [dm.datasets[split][i].points for i in range(len(dm.datasets[split]))]


def test_a_run_module_tests_the_pairs_a_test_module_tests(tiny_prepared):
    cfg = load_config("smoke", ["data.max_points=64"])  # clouds subsampled: the seed picks them
    run = I2PDataModule(
        cfg,
        tiny_prepared,
        train_scenes=["chess"],
        test_scenes=["office"],
        seed=3,
        splits=("train", "test"),
        test_seed=0,
    )
    run.prepare_data()
    run.setup("fit")
    run.setup("test")
    alone = I2PDataModule(cfg, tiny_prepared, test_scenes=["office"], splits=("test",))
    alone.setup("test")
    seeded = I2PDataModule(cfg, tiny_prepared, test_scenes=["office"], seed=3, splits=("test",))
    seeded.setup("test")

    assert {p.scene for p in run.datasets["train"].pairs} == {"chess"}
    assert [p.pair_id for p in run.datasets["test"].pairs] == [
        p.pair_id for p in alone.datasets["test"].pairs
    ]
    ours, theirs, other = _points(run, "test"), _points(alone, "test"), _points(seeded, "test")
    assert all(np.array_equal(a, b) for a, b in zip(ours, theirs, strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(ours, other, strict=True))
    assert run.resolved_for("train").root == run.resolved_for("test").root == run.resolved.root


def test_the_test_split_reads_the_test_data(tiny_prepared, tmp_path):
    import shutil

    other = tmp_path / "other"
    shutil.copytree(tiny_prepared, other)
    cfg = load_config("smoke")
    dm = I2PDataModule(cfg, tiny_prepared, splits=("train", "test"), test_data=other)
    dm.prepare_data()
    assert dm.resolved_for("train").root == tiny_prepared.resolve()
    assert dm.resolved_for("test").root == other.resolve()
    assert dm.need(str(other)) == {"test": None} and dm.need() == {"train": None, "test": None}
    test_only = I2PDataModule(cfg, other, splits=("test",))
    assert test_only.resolved.root == other.resolve()
