"""Reading what a training logged: the CSV logger's metrics of ``results/trainings/<id>``."""

from __future__ import annotations

from pathlib import Path


def logged_values(train_dir: Path, key: str) -> list[float]:
    """Every value logged under ``key`` (e.g. ``train/pose_loss_step``) by the first run of a
    training."""
    text = (Path(train_dir) / "logs" / "version_0" / "metrics.csv").read_text()
    header, *rows = [line.split(",") for line in text.strip().splitlines()]
    col = header.index(key)
    return [float(r[col]) for r in rows if r[col]]
