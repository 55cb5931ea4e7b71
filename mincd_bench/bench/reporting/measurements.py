"""Benchmark measurements (``results/bench/*.json``, written by ``make bench``) for Table 8, and the
writer some benchmarks share (:func:`write_bench`).

Read into ``(method, profile) -> {train_step_ms, params, peak_memory_mb, device, file}``. Two file
shapes contribute; anything else (e.g. the PnP layer benchmarks) is ignored:

1. ``benchmarks/matr.py``'s output, the method being the file's stem (or ``"method"``)::

       {"meta": {"cpus": 2, "cuda": false, "gpu": ...},
        "results": [{"profile": "cpu", "step_s": 0.81, "parameters": {"total": 1234567},
                     "peak_rss_mib": 950.0, "peak_gpu_mib": ...}]}

   ``train_step_ms`` = 1000 x ``step_s`` (one forward+backward+optimiser step), ``params`` =
   ``parameters.total``, ``peak_memory_mb`` = ``peak_gpu_mib`` when present (GPU memory, as the
   paper reports), else ``peak_rss_mib`` (the process's peak RSS; the device says which).
2. Already in the fields above: ``{"method": "matr", "profiles": {"cpu": {...}}}`` or
   ``{"methods": {"matr": {"cpu": {...}}}}`` (``benchmarks/methods.py``'s ``methods.json``: the four
   methods measured in one process, interleaved on the same batches).

Where two files have the same (method, profile), a file of shape 2 wins over one of shape 1 (so
Table 8's rows all come from ``methods.json`` once it exists, MATR's included, and their ratios are
those of one measurement), then the later file name.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from mincd_bench.bench.reporting.records import results_dir

Measurements = dict[tuple[str, str], dict[str, Any]]


def bench_dir() -> Path:
    return results_dir() / "bench"


def _from_results(body: dict, fallback_method: str) -> dict[str, dict[str, dict[str, Any]]]:
    meta = body.get("meta") if isinstance(body.get("meta"), dict) else {}
    where = meta.get("gpu") or (f"CPU x{meta['cpus']}" if meta.get("cpus") else "CPU")
    out: dict[str, dict[str, Any]] = {}
    for r in body["results"]:
        if not isinstance(r, dict) or not isinstance(r.get("profile"), str):
            continue
        fields: dict[str, Any] = {}
        if isinstance(r.get("step_s"), (int, float)):
            fields["train_step_ms"] = 1000.0 * float(r["step_s"])
        params = r.get("parameters")
        params = params.get("total") if isinstance(params, dict) else params
        if isinstance(params, (int, float)):
            fields["params"] = params
        gpu, rss = r.get("peak_gpu_mib"), r.get("peak_rss_mib")
        if isinstance(gpu, (int, float)):
            fields["peak_memory_mb"], memory = float(gpu), "GPU memory"
        elif isinstance(rss, (int, float)):
            fields["peak_memory_mb"], memory = float(rss), "peak RSS"
        else:
            memory = "no memory"
        fields["device"] = f"{where}, {memory}"
        out[r["profile"]] = fields
    return {str(body.get("method") or fallback_method): out}


def load_measurements(directory: Path | None = None) -> Measurements:
    """``(method, profile) -> fields``, from every readable ``*.json`` of the bench folder."""
    found: list[tuple[int, str, str, str, dict]] = []  # (shape rank, file, method, profile, fields)
    folder = Path(directory or bench_dir())
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            body = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(body, dict):
            continue
        if isinstance(body.get("results"), list):
            methods, rank = _from_results(body, path.stem), 0
        elif isinstance(body.get("methods"), dict):
            methods, rank = body["methods"], 1
        elif isinstance(body.get("method"), str):
            methods, rank = {body["method"]: body.get("profiles")}, 1
        else:
            continue
        for method, profiles in methods.items():
            for profile, fields in (profiles or {}).items() if isinstance(profiles, dict) else []:
                if isinstance(fields, dict):
                    found.append((rank, path.name, str(method), str(profile), fields))
    out: Measurements = {}
    for _, name, method, profile, fields in sorted(found, key=lambda f: (f[0], f[1])):
        out[(method, profile)] = dict(fields, file=name)
    return out


def bench_meta() -> dict[str, Any]:
    """Where and when a benchmark ran: the ``meta`` of its JSON (machine, CPUs, torch, date)."""
    import platform
    import time

    import torch

    return {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }


def write_bench(out: Path, body: dict[str, Any], markdown: str, tag: str) -> None:
    """``out``.json (``body``) and ``out``.md (``markdown``) side by side, and one line saying
    so."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(body, indent=2) + "\n")
    out.with_suffix(".md").write_text(markdown)
    from mincd_bench.log import info

    info(f"[{tag}] wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}")
