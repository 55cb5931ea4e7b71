"""Every repository path the README, the docs and the code's comments name exists (a renamed or
removed file leaves no dangling reference)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOP = (
    "mincd_bench",
    "docs",
    "results",
    "scripts",
    "benchmarks",
    "experiments",
    "baselines",
    "tests",
)
# a path as prose names it: a top-level folder, then path characters, ending in a file or folder
PATH = re.compile(r"(?<![\w./$-])((?:" + "|".join(TOP) + r")/[\w./{}<>*,-]*[\w/}>*])")
PLACEHOLDER = re.compile(r"[<>*{}]|\b[A-Z]{3,}\b|\.\.\.|[a-z]N\b|[a-z]N\.")
# produced by a run, not committed: named as where output goes
OUTPUTS = (
    "results/runs",
    "results/trainings",
    "results/tables",
    "results/LEADERBOARD",
    "results/pretrain",
)


def _named(text: str) -> set[str]:
    return {m.rstrip("./") for m in PATH.findall(text) if not PLACEHOLDER.search(m)}


def _missing(files) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for f in files:
        text = f.read_text(encoding="utf-8")
        for name in sorted(_named(text)):
            if name.startswith(OUTPUTS) or (ROOT / name).exists():
                continue
            if (ROOT / name).with_suffix(".py").exists():  # a module named by its dotted path
                continue
            out.setdefault(str(f.relative_to(ROOT)), []).append(name)
    return out


def test_the_readme_and_the_docs_name_only_files_that_exist():
    docs = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "CHANGELOG.md"]
    docs += sorted((ROOT / "docs").glob("*.md"))
    assert _missing(docs) == {}


def test_the_code_names_only_files_that_exist():
    code = sorted((ROOT / "mincd_bench").rglob("*.py")) + sorted(
        (ROOT / "experiments").rglob("*.yaml")
    )
    assert _missing(code) == {}
