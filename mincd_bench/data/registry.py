"""Dataset names -> prepared folders: an embedded synthetic stand-in
(:mod:`mincd_bench.data.standins`), rendered and prepared on first use
(:mod:`mincd_bench.data.render_plan`), or a prepared folder given by path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mincd_bench.data.prepared import is_prepared, require_complete
from mincd_bench.data.render_plan import ensure_synthetic
from mincd_bench.data.standins import ALIASES, SYNTHETIC, data_home
from mincd_bench.data.summary import PrepareSummary
from mincd_bench.errors import InputError


@dataclass
class ResolvedData:
    """A prepared dataset folder and where it came from (``summary``: None for a folder that
    ``data prepare`` did not write, or a stand-in not prepared yet)."""

    name: str
    root: Path
    synthetic: bool
    summary: PrepareSummary | None = None


def resolve_data(
    data: str | Path, create: bool = True, progress: bool = True, need=None
) -> ResolvedData:
    """``synthetic`` / a stand-in name / a prepared folder -> :class:`ResolvedData`; ``need``: what
    of a synthetic stand-in to render and prepare (see :func:`ensure_synthetic`)."""
    text = str(data)
    name = ALIASES.get(text, text)
    if name in SYNTHETIC:
        root = (
            ensure_synthetic(name, progress, need=need)
            if create
            else data_home() / f"{name}-prepared"
        )
        return ResolvedData(name, root, True, PrepareSummary.read(root))
    root = Path(text).expanduser()
    if not root.exists():
        names = ", ".join(["synthetic", *SYNTHETIC])
        raise InputError(text, f"expected a prepared dataset folder or one of: {names}")
    require_complete(root)  # a folder `data prepare` did not finish: the command that finishes it
    if not is_prepared(root):
        raise InputError(
            root,
            "expected a prepared dataset (metadata/*.pkl); for a raw release run "
            f"`mincd-bench data prepare {root} --out {root}-prepared` first",
        )
    summary = PrepareSummary.read(root)
    if summary is None:
        return ResolvedData(root.name, root.resolve(), False)
    return ResolvedData(summary.dataset, root.resolve(), summary.synthetic, summary)
