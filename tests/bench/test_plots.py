"""The table PNG: its caption's provenance travels with it, and a cell of ours that was not run is
drawn differently from a measured 0."""

import numpy as np
from PIL import Image

from mincd_bench.bench.reporting.plots import _panel_data, caption_lines, caption_text, plot_table
from mincd_bench.bench.reporting.tables import render_table
from tests.bench.test_tables import S17, metrics, rec, setup_table


def table4(matr_metrics):
    """Table 4 with the oracle's record, and MATR's with ``matr_metrics`` (None: MATR not run)."""
    plan, env = setup_table(4, (0,))
    records = dict([rec(plan, "oracle", "std", "gt_1px", 0, metrics(S17, 0.90, 0.95, step=0.0))])
    if matr_metrics is not None:
        records.update([rec(plan, "matr", "std", "", 0, matr_metrics)])
    return render_table(plan, records, {}, env, measurements={})


def zeros():
    out = metrics(S17, 0.0, 0.0, step=0.0)
    for m in out.values():
        m["RR@0.1"] = 0.0
    return out


def test_the_caption_is_in_the_png_metadata_and_plain(tmp_path):
    rt = table4(zeros())
    path = plot_table(rt, tmp_path / "t4.png")
    text = Image.open(path).text
    assert text["Description"] == caption_text(rt)
    assert text["Title"] == "Table 4"
    assert "profile smoke" in text["Description"] and "seed 0" in text["Description"]
    assert "git: 0123456789ab" in text["Description"]  # the fake records' commit
    assert "**" not in text["Description"] and "`" not in text["Description"]
    assert len(text["Description"].splitlines()) == len(rt.caption)


def test_not_run_is_drawn_unlike_zero(tmp_path):
    zero, not_run = table4(zeros()), table4(None)
    assert caption_text(zero) == caption_text(
        not_run
    )  # same records' provenance: only the cells differ
    *_, ours0, _, _, missing0 = _panel_data(zero, zero.table.blocks[0])
    *_, ours1, _, _, missing1 = _panel_data(not_run, not_run.table.blocks[0])
    matr = 0  # the first series is MATR
    assert ours0[matr] == [0.0] * len(ours0[matr]) and set(missing0[matr]) == {""}
    assert all(np.isnan(ours1[matr])) and set(missing1[matr]) == {"not run"}
    a = np.asarray(Image.open(plot_table(zero, tmp_path / "zero.png")).convert("RGB"))
    b = np.asarray(Image.open(plot_table(not_run, tmp_path / "not_run.png")).convert("RGB"))
    assert a.shape == b.shape
    rows = np.nonzero((a != b).any(axis=(1, 2)))[0]
    assert rows.size > 0
    caption_top = a.shape[0] - int(
        100 * (0.1 + 0.13 * len(caption_lines(zero)) + 0.1)
    )  # the drawn caption's band
    assert rows.max() < caption_top  # the difference is in the panels, not in the caption
