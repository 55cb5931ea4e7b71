"""Sinkhorn backward memory -> results/bench/sinkhorn_memory.json and .md.

BPnPNet's assignment (:func:`mincd_bench.geometry.sinkhorn.log_sinkhorn`, 100 log-domain iterations,
temperature 0.1, float32, one sample) forward + backward at m = n = 500 and 1000, with plain
autograd through the unrolled iterations (``backward="autograd"``), with each iteration recomputed
in the backward by torch.utils.checkpoint (``"checkpoint"``) and by the hand-written reverse pass
(``"fused"``, BPnPNet's default). Each case runs in a fresh subprocess
(single-threaded, glibc mmap threshold 64 KiB so freed blocks go back): peak RSS (VmHWM, reset
through /proc/self/clear_refs once the inputs exist) minus the RSS before the call, and the wall
time of that one call.

Usage: python benchmarks/sinkhorn_memory.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))


MODES = ("autograd", "checkpoint", "fused")


def child(size: int, mode: str) -> dict:
    import torch
    from pnp import _peak_kib, _reset_peak  # the PnP benchmark's peak-RSS readers

    from mincd_bench.geometry.sinkhorn import log_sinkhorn

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    dists = torch.rand(1, size, size, generator=g).requires_grad_()
    weights = torch.randn(1, size, size, generator=g)
    log_sinkhorn(
        -dists[:, :8, :8], iterations=2, temperature=0.1, backward=mode
    ).exp().sum().backward()
    dists.grad = None
    rss = next(
        int(x.split()[1])
        for x in Path("/proc/self/status").read_text().splitlines()
        if x.startswith("VmRSS:")
    )
    if not _reset_peak():
        raise SystemExit("cannot reset the peak RSS (/proc/self/clear_refs)")
    start = time.perf_counter()
    (
        weights * log_sinkhorn(-dists, iterations=100, temperature=0.1, backward=mode).exp()
    ).sum().backward()
    seconds = time.perf_counter() - start
    return {
        "m": size,
        "n": size,
        "backward": mode,
        "checkpoint": mode != "autograd",
        "peak_rss_increase_mib": (_peak_kib() - rss) / 1024,
        "seconds": seconds,
        "plan_mib": size * size * 4 / 2**20,
    }


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        print(json.dumps(child(int(sys.argv[2]), sys.argv[3])))
        return
    env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536", "OMP_NUM_THREADS": "1"}
    rows = []
    for size in (500, 1000):
        for mode in MODES:
            proc = subprocess.run(
                [sys.executable, __file__, "--child", str(size), mode],
                capture_output=True,
                text=True,
                cwd=ROOT,
                env=env,
                check=True,
            )
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            print(rows[-1])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "sinkhorn_memory.json").write_text(
        json.dumps({"rows": rows, "iterations": 100, "dtype": "float32"}, indent=2)
    )
    lines = [
        "# Sinkhorn backward memory (100 iterations, float32, one sample, fwd + bwd)",
        "",
        "| m = n | backward | peak RSS increase (MiB) | one (M, N) plan (MiB) | time (s) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        mode = {
            "autograd": "unrolled autograd",
            "checkpoint": "torch.utils.checkpoint per iteration",
            "fused": "fused reverse pass (default)",
        }[r["backward"]]
        lines.append(
            f"| {r['m']} | {mode} | {r['peak_rss_increase_mib']:.0f} | {r['plan_mib']:.1f} | "
            f"{r['seconds']:.2f} |"
        )
    (OUT / "sinkhorn_memory.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
