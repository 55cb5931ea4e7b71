"""What rendering and preparing a synthetic stand-in costs on this machine, for the estimate the
suite announces before it starts.

A render or prepare that finishes records its rate here (``.rates.json`` under the data root),
as seconds per frame or per fragment of one process on an otherwise idle machine: the measured time
is divided by the slowdown the machine's load at its start implies. An estimate multiplies that rate
back by the slowdown of the load now. Before any measurement here, the defaults below stand in:
rates of one process with one thread on a 2-core AMD EPYC (benchmarks/first_use.py,
results/bench/first_use.md).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
from dataclasses import dataclass
from pathlib import Path

from mincd_bench.atomic import atomic_write_text

RATES_FILE = ".rates.json"
# render one 640x480 frame (ray casting, shading, PNG writing), scene builds included
RENDER_S_PER_FRAME = 0.19
BUILD_S_PER_SCENE = 1.5  # meshes and textures of one scene, in each process that renders it
PREPARE_S_PER_FRAGMENT = 0.70  # fuse 25 depth frames at 2 cm, normals, overlap, write
START_S = 8.0  # spawning the worker processes and importing open3d / torch in them, both passes


def cores() -> int:
    return os.cpu_count() or 1


def load() -> float:
    """Runnable processes, averaged over the last minute (0 where the OS does not say)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return 0.0


def slowdown(processes: int, load_now: float) -> float:
    """How much slower each of ``processes`` runs beside ``load_now`` other runnable processes than
    on an idle machine: 1 while they all find a free core."""
    return max(1.0, (load_now + processes) / cores())


@dataclass(frozen=True)
class Rates:
    render_s_per_frame: float = RENDER_S_PER_FRAME
    prepare_s_per_fragment: float = PREPARE_S_PER_FRAGMENT
    measured: bool = False  # False: the defaults above


def machine() -> str:
    """The CPU the rates hold for (a data root shared by other machines keeps theirs apart)."""
    return f"{platform.machine()} {platform.processor() or '?'} x{cores()}"


def _path(home: Path) -> Path:
    return Path(home) / RATES_FILE


def _read(home: Path) -> dict:
    try:
        body = json.loads(_path(home).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return body if isinstance(body, dict) else {}


def rates(home: Path) -> Rates:
    """The rates last measured on this machine under ``home`` (the data root), else the
    defaults."""
    mine = _read(home).get(machine())
    try:
        return Rates(float(mine["render_s_per_frame"]), float(mine["prepare_s_per_fragment"]), True)
    except (TypeError, KeyError, ValueError):
        return Rates()


def record(home: Path, key: str, seconds: float, units: int, processes: int, load_at_start: float):
    """Keeps the rate of a finished render (``key`` ``render_s_per_frame``) or prepare
    (``prepare_s_per_fragment``): ``units`` frames or fragments in ``seconds`` on ``processes``
    processes, started beside ``load_at_start``."""
    if units < 1 or seconds <= 0:
        return
    body = _read(home)
    mine = {
        "render_s_per_frame": RENDER_S_PER_FRAME,
        "prepare_s_per_fragment": PREPARE_S_PER_FRAGMENT,
        **body.get(machine(), {}),
    }
    mine[key] = seconds * processes / units / slowdown(processes, load_at_start)
    body[machine()] = mine
    with contextlib.suppress(OSError):  # a read-only data root: the estimate keeps the defaults
        atomic_write_text(_path(home), json.dumps(body, indent=1, sort_keys=True))
