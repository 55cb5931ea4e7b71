"""The paper's numbers in baselines/ against the seed's LaTeX: a hand-picked sample, then every
line."""

import re

import pytest

from mincd_bench.bench.reporting.baselines import load_baselines, paper_value, read_baselines
from mincd_bench.config import ROOT

SEED = ROOT.parent / "shared" / "seed" / "000_ce84eb535ae49681.txt"
pytestmark = pytest.mark.skipif(not SEED.is_file(), reason=f"the seed paper is not at {SEED}")


def latex_lines() -> list[str]:
    return SEED.read_text().splitlines()


def latex_cells(line: str) -> list[str]:
    """The cells of one LaTeX tabular row, as plain text (colour, bold and math markup removed)."""
    line = line.strip()
    assert line.endswith("\\\\"), line
    out = []
    for cell in line[:-2].split("&"):
        t = cell.strip()
        t = t.replace("$\\rightarrow$", "→").replace("$^\\dag$", "†").replace("$\\approx$", "≈")
        t = t.replace("$\\uparrow$", "↑").replace("\\%", "%").replace("$s_{\\text{th}}$", "s_th")
        t = re.sub(r"\$?L_\{\\text\{(\w+)\}\}\$?", r"L_\1", t)
        t = re.sub(r"\$e\^\{(-[\d.]+)\}\$", r"e^\1", t)
        t = (
            t.replace("\\textcolor{blue}", "")
            .replace("\\textbf", "")
            .replace("{", "")
            .replace("}", "")
        )
        out.append(" ".join(t.replace("$", "").split()))
    return out


def row_of(
    table_label: str, block_header: str, row_label: str
) -> tuple[list[str], list[str], bool]:
    """(header cells, row cells, bold flags) of a row in the tabular labelled ``table_label``.

    ``block_header`` is the first header cell plus the first column label (``"RR|Office→Office"``)
    to find a block of a multi-block table, or ``""`` for a one-block table.
    """
    lines = latex_lines()
    end = next(i for i, line in enumerate(lines) if f"\\label{{{table_label}}}" in line)
    start = max(i for i in range(end) if "\\begin{tabular}" in lines[i])
    header = None
    for i in range(start + 1, end):
        if "&" not in lines[i]:
            continue
        cells = latex_cells(lines[i])
        is_header = (
            i > 0 and lines[i - 1].strip() == "\\hline" and lines[i + 1].strip() == "\\hline"
        )
        if is_header:
            header = cells if (not block_header or "|".join(cells[:2]) == block_header) else None
            continue
        if header is not None and cells[0] == row_label:
            raw = lines[i].strip()[:-2].split("&")
            return header, cells, ["\\textbf" in c for c in raw]
    raise AssertionError(f"row {row_label!r} of {block_header!r} not found in {table_label}")


def latex_cell(table_label, block_header, row_label, column) -> tuple[str, bool]:
    header, cells, bold = row_of(table_label, block_header, row_label)
    j = header.index(column)
    return cells[j], bold[j]


# (table, block, row, column, value typed from the paper, bold there, LaTeX label, block header)
SAMPLE = [
    (1, "chess-IR", "P2-Net", "Chess→Pumpkin", 0.421, False, "tab:res_1", "IR|Chess→Chess"),
    (1, "chess-IR", "+BPnPNet", "Chess→Pumpkin", 0.450, True, "tab:res_1", "IR|Chess→Chess"),
    (1, "chess-RR", "MATR", "Chess→Chess", 1.000, True, "tab:res_1", "RR|Chess→Chess"),
    (1, "chess-RR", "+MinCD-Net", "AVG†", 0.592, True, "tab:res_1", "RR|Chess→Chess"),
    (1, "office-IR", "+Diff. PnP", "Office→Heads", 0.532, False, "tab:res_1", "IR|Office→Office"),
    (1, "office-RR", "+BPnPNet", "Office→Fire", 0.781, True, "tab:res_1", "RR|Office→Office"),
    (1, "office-RR", "MATR", "AVG†", 0.491, False, "tab:res_1", "RR|Office→Office"),
    (1, "kitchen-IR", "MATR", "Kitchen→Pumpkin", 0.612, False, "tab:res_1", "IR|Kitchen→Kitchen"),
    (1, "kitchen-RR", "+BPnPNet", "Kitchen→Chess", 0.954, True, "tab:res_1", "RR|Kitchen→Kitchen"),
    (1, "kitchen-RR", "P2-Net", "Kitchen→Office", 0.250, False, "tab:res_1", "RR|Kitchen→Kitchen"),
    (2, "rgbd-IR", "+MinCD-Net", "Average", 0.371, True, "tab:res_2", "IR|Kit→Rgbd-S1"),
    (2, "rgbd-RR", "+Diff. PnP", "Kit→Rgbd-S2", 0.943, False, "tab:res_2", "RR@0.1|Kit→Rgbd-S1"),
    (2, "scan-IR", "+Diff. PnP", "Kit→Scan-S2", 0.552, True, "tab:res_2", "IR|Kit→Scan-S1"),
    (2, "scan-RR", "+MinCD-Net", "Kit→Scan-S4", 0.720, True, "tab:res_2", "RR@0.05|Kit→Scan-S1"),
    (2, "self-IR", "+Diff. PnP", "Kit→Self-S6", 0.608, False, "tab:res_2", "IR|Kit→Self-S1"),
    (2, "self-RR", "+BPnPNet", "Average", 0.580, False, "tab:res_2", "RR@0.05|Kit→Self-S1"),
    (3, "scannet", "IR", "FreeReg", 0.568, True, "tab:res_3", ""),
    (3, "scannet", "RR", "Glue", 0.065, False, "tab:res_3", ""),
    (4, "rgbdv2", "RR@0.1", "Diff-Reg", 0.862, False, "tab:res_4", ""),
    (4, "rgbdv2", "IR", "MinCD-Net†", 0.581, True, "tab:res_4", ""),
    (5, "sth", "Recall", "e^-0.4", 0.722, False, "tab:ab_1", ""),
    (5, "sth", "Avg. Num", "e^-0.5", 14.2, False, "tab:ab_1", ""),
    (6, "losses", "RR", "L_corr+L_key", 0.516, False, "tab:ab_2", ""),
    (6, "losses", "IR", "Gain", 9.4, True, "tab:ab_2", ""),
    (7, "detectors", "RR", "SuperPoint", 0.649, False, "tab:ab_3", ""),
    (7, "detectors", "IR", "Uni. sampled", 0.542, False, "tab:ab_3", ""),
    (8, "efficiency", "+BPnPNet", "GPU memory/MB", 8242, False, "tab:ab_4", ""),
    (8, "efficiency", "+MinCD-Net", "RR", 64.7, True, "tab:ab_4", ""),
]


@pytest.mark.parametrize("table,block,row,column,value,bold,label,header", SAMPLE)
def test_sample_cells_match_the_seed(table, block, row, column, value, bold, label, header):
    pv = paper_value(load_baselines(table), block, row, column, None)
    assert pv is not None, (block, row, column)
    assert pv.value == pytest.approx(value, abs=1e-9)
    assert pv.bold == bold
    text, latex_bold = latex_cell(label, header, row, column)
    assert text == pv.printed
    assert float(re.search(r"-?\d+(\.\d+)?", text).group(0)) == pytest.approx(pv.value)
    assert latex_bold == bold


def test_na_cells_have_no_value():
    t3 = paper_value(load_baselines(3), "scannet", "RR", "LCD", None)
    assert t3.value is None and t3.printed == "N/A" and t3.metric == "RR@0.3"
    t5 = paper_value(load_baselines(5), "sth", "Precision", "e^-0.1", None)
    assert t5.value is None and t5.printed == "N/A"
    assert latex_cell("tab:res_3", "", "RR", "LCD")[0] == "N/A"


def test_table8_increase_is_its_own_number():
    b = load_baselines(8)
    assert paper_value(b, "efficiency", "+Diff. PnP", "Runtime/ms", "train_step_ms").value == 152
    assert (
        paper_value(b, "efficiency", "+Diff. PnP", "Runtime/ms", "train_step_ms_increase").value
        == 25
    )
    assert paper_value(b, "efficiency", "+MinCD-Net", "GPU memory/MB", None).value == 8353


COUNTS = {1: 240, 2: 192, 3: 12, 4: 20, 5: 15, 6: 8, 7: 10, 8: 16 + 9}


@pytest.mark.parametrize("table", sorted(COUNTS))
def test_every_line_matches_its_seed_line(table):
    """Each CSV line's printed text and number sit in the LaTeX row it names, in column order."""
    lines = latex_lines()
    rows = read_baselines(table)
    assert len(rows) == COUNTS[table]
    by_line: dict[int, list] = {}
    for r in rows:
        assert r.table == table
        by_line.setdefault(r.seed_line, []).append(r)
    for n, group in by_line.items():
        cells = latex_cells(lines[n - 1])
        main = [r for r in group if not r.metric.endswith("_increase")]
        assert cells[0] == main[0].row and all(r.row == cells[0] for r in group), n
        assert [r.printed for r in main] == cells[1:], n
        for r in group:
            numbers = re.findall(r"-?\d+(?:\.\d+)?", r.printed)
            if r.value is None:
                assert r.printed == "N/A"
            elif r.metric.endswith("_increase"):
                assert float(numbers[1]) == pytest.approx(r.value)
            else:
                assert float(numbers[0]) == pytest.approx(r.value)
