"""scripts/import_graph.py on a tiny synthetic package: one known cycle, one known upward import."""

from __future__ import annotations

import textwrap
from pathlib import Path

from tests.scripts import load_script

ROOT = Path(__file__).resolve().parent.parent


def _script():
    return load_script("scripts/import_graph.py", "import_graph")


def _package(tmp_path: Path) -> Path:
    files = {
        "__init__.py": "",
        "errors.py": "class InputError(Exception):\n    pass\n",
        "geometry/__init__.py": "",
        "geometry/se3.py": "import numpy\nfrom pkg.errors import InputError\n\n\ndef long():\n"
        + "    x = 1\n" * 9
        + "    return x\n",
        "data/__init__.py": "",
        "data/reader."
        "py": "import os.path\n\n\ndef read():\n    from pkg.bench.lock import lock  # upward\n"
        "    from ..geometry import se3\n    return lock, se3\n",
        "bench/__init__.py": "",
        "bench/lock.py": "from pkg.bench import runner\n\n\ndef lock():\n    pass\n",
        "bench/runner.py": "from . import lock\nimport pkg.errors\n",
        "cli.py": "from pkg.bench.runner import lock\n",
    }
    for name, text in files.items():
        path = tmp_path / "pkg" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    return tmp_path / "pkg"


def test_edges_cycles_and_upward_imports(tmp_path):
    graph = _script()
    report = graph.analyse(_package(tmp_path))
    assert report.edges == {
        "pkg": set(),
        "pkg.errors": set(),
        "pkg.geometry": set(),
        "pkg.geometry.se3": {"pkg.errors"},
        "pkg.data": set(),
        "pkg.data.reader": {"pkg.bench.lock", "pkg.geometry.se3"},
        "pkg.bench": set(),
        "pkg.bench.lock": {"pkg.bench.runner"},
        "pkg.bench.runner": {"pkg.bench.lock", "pkg.errors"},
        "pkg.cli": {"pkg.bench.runner"},
    }
    assert report.cycles == [["pkg.bench.lock", "pkg.bench.runner"]]
    assert report.upward == [("pkg.data.reader", "pkg.bench.lock")]
    assert report.unlayered == []
    assert report.largest_file == ("pkg/geometry/se3.py", 15)
    assert report.longest_function == ("pkg.geometry.se3:long", 11)


def test_printed_report(tmp_path, capsys):
    graph = _script()
    assert graph.main([str(_package(tmp_path))]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "10 modules, 7 import edges (function-level imports included)",
        "cycles (strongly connected components of more than one module): 1",
        "  pkg.bench.lock <-> pkg.bench.runner",
        "upward imports (against the layer order): 1 module edges, 1 layer pairs (data -> bench)",
        "  pkg.data.reader (data) -> pkg.bench.lock (bench)",
        "largest file: pkg/geometry/se3.py (15 lines)",
        "longest function: pkg.geometry.se3:long (11 lines)",
    ]
