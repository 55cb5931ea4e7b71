"""PnP-layer benchmark -> results/bench/pnp.json and pnp.md.

1. Accuracy on random camera problems (K = 585/585/320/240, 640x480, points 1-5 m ahead, random
   pose; N = 100, 1 px Gaussian noise, 0 % and 20 % uniform-pixel outliers): median rotation
   (deg) and translation (cm) errors of our weighted EPnP and EPnP+LM (Huber 2 px on the outlier
   set) next to ``cv2.solvePnP`` with SOLVEPNP_EPNP and SOLVEPNP_ITERATIVE on the same problems.
2. Noise-free recovery (max errors) for N = 4, 6, 100, planar and not.
3. Gradient checks in float64: analytic (implicit) vs central finite differences for EPnP+LM
   (points, pixels, weights; with and without Huber), the declarative layer (weights), Sinkhorn
   and Chamfer, plus implicit vs autograd through 40 unrolled Gauss-Newton steps.
4. Speed (torch single-threaded, median of repeats after a warm-up; wall and process CPU time):
   EPnP layer B = 16, N = 1000; declarative layer m = n = 500 (B = 4); Chamfer 2048 x 2048 with its
   peak memory (fresh subprocess, peak RSS reset through /proc/self/clear_refs), each next to an
   OpenCV (or, for Chamfer, SciPy KD-tree) per-sample loop for the forward part.

Usage: python benchmarks/pnp.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "bench"
K = torch.tensor([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
SIZE = torch.tensor([640.0, 480.0], dtype=torch.float64)


# ----------------------------------------------------------------------------------------------
# problems and errors


def problems(b, n, *, noise=0.0, outliers=0.0, planar=False, seed=0):
    """``(points (B, N, 3), pixels (B, N, 2), cloud_to_camera (B, 4, 4))`` in float64."""
    from mincd_bench.geometry.camera import apply_transform, backproject, inverse_transform, project
    from mincd_bench.geometry.se3 import so3_exp

    g = torch.Generator().manual_seed(seed)
    uv = torch.rand(b, n, 2, generator=g, dtype=torch.float64) * SIZE
    if planar:
        normal = torch.nn.functional.normalize(
            torch.randn(b, 3, generator=g, dtype=torch.float64) * 0.3
            + torch.tensor([0, 0, 1.0], dtype=torch.float64),
            dim=-1,
        )
        depth = (
            3.0
            / (backproject(uv, torch.ones(b, n, dtype=torch.float64), K) @ normal[..., None])[
                ..., 0
            ]
        )
    else:
        depth = 1 + 4 * torch.rand(b, n, generator=g, dtype=torch.float64)
    cam = backproject(uv, depth, K)
    axis = torch.nn.functional.normalize(
        torch.randn(b, 3, generator=g, dtype=torch.float64), dim=-1
    )
    pose = torch.eye(4, dtype=torch.float64).repeat(b, 1, 1)
    pose[:, :3, :3] = so3_exp(axis * math.pi * torch.rand(b, 1, generator=g, dtype=torch.float64))
    pose[:, :3, 3] = torch.randn(b, 3, generator=g, dtype=torch.float64)
    pixels = project(cam, K)[0] + noise * torch.randn(b, n, 2, generator=g, dtype=torch.float64)
    mask = torch.rand(b, n, generator=g, dtype=torch.float64) < outliers
    pixels = torch.where(
        mask[..., None], torch.rand(b, n, 2, generator=g, dtype=torch.float64) * SIZE, pixels
    )
    return apply_transform(cam, inverse_transform(pose)), pixels, pose


def errors(est, gt):
    """``(rotation error (B,) deg, translation error (B,) m)``."""
    from mincd_bench.geometry.se3 import rotation_angle

    rot = rotation_angle(est[:, :3, :3].transpose(1, 2) @ gt[:, :3, :3]) * 180 / math.pi
    return rot, (est[:, :3, 3] - gt[:, :3, 3]).norm(dim=-1)


def opencv_loop(points, pixels, flag):
    out = torch.eye(4, dtype=torch.float64).repeat(points.shape[0], 1, 1)
    kk = K.numpy()
    for i in range(points.shape[0]):
        ok, rvec, tvec = cv2.solvePnP(points[i].numpy(), pixels[i].numpy(), kk, None, flags=flag)
        if ok:
            out[i, :3, :3] = torch.from_numpy(cv2.Rodrigues(rvec)[0])
            out[i, :3, 3] = torch.from_numpy(tvec[:, 0])
    return out


def timed(fn, repeats):
    """Median wall and process-CPU seconds of ``fn()`` over ``repeats`` runs after one warm-up."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return {
        "wall_ms": 1e3 * statistics.median(wall),
        "cpu_ms": 1e3 * statistics.median(cpu),
        "repeats": repeats,
    }


# ----------------------------------------------------------------------------------------------
# sections


def accuracy(count):
    from mincd_bench.geometry.epnp import solve_pnp, weighted_epnp

    rows = []
    for outliers, huber in ((0.0, None), (0.2, None), (0.2, 2.0)):
        p, u, gt = problems(count, 100, noise=1.0, outliers=outliers, seed=int(outliers * 100) + 1)
        res = solve_pnp(p, u, K, huber=huber)
        closed, _ = weighted_epnp(p, u, K, huber=huber, robust_iterations=3 if huber else 0)
        kernel = f"Huber {huber:g} px" if huber else "none"
        cands = [
            (f"ours EPnP{' + IRLS' if huber else ''}", kernel, closed),
            ("ours EPnP + LM", kernel, res.cloud_to_camera),
        ]
        if huber is None:
            cands += [
                ("cv2 EPNP", "none", opencv_loop(p, u, cv2.SOLVEPNP_EPNP)),
                ("cv2 ITERATIVE", "none", opencv_loop(p, u, cv2.SOLVEPNP_ITERATIVE)),
            ]
        for name, kern, est in cands:
            rot, trans = errors(est, gt)
            rows.append(
                {
                    "method": name,
                    "outliers": outliers,
                    "kernel": kern,
                    "problems": count,
                    "median_rot_deg": rot.median().item(),
                    "median_trans_cm": 100 * trans.median().item(),
                    "p90_rot_deg": rot.quantile(0.9).item(),
                    "p90_trans_cm": 100 * trans.quantile(0.9).item(),
                    "converged_share": res.converged.double().mean().item()
                    if "LM" in name
                    else None,
                }
            )
    return rows


def recovery(count):
    from mincd_bench.geometry.epnp import solve_pnp

    rows = []
    for planar in (False, True):
        for n in (4, 6, 100):
            p, u, gt = problems(count, n, planar=planar, seed=10 + n)
            res = solve_pnp(p, u, K)
            rot, trans = errors(res.cloud_to_camera, gt)
            rows.append(
                {
                    "n": n,
                    "planar": planar,
                    "problems": count,
                    "max_rot_rad": (rot.max() * math.pi / 180).item(),
                    "max_trans_m": trans.max().item(),
                    "converged_share": res.converged.double().mean().item(),
                }
            )
    return rows


def _fd_error(fn, inputs, eps=1e-6):
    """Max |analytic - central-difference| Jacobian entry and max |Jacobian| over all inputs."""
    inputs = [t.detach().clone().requires_grad_() for t in inputs]
    out = fn(*inputs).flatten()
    worst, scale = 0.0, 0.0
    for idx, x in enumerate(inputs):
        ana = torch.stack(
            [
                torch.autograd.grad(out[i], x, retain_graph=True)[0].flatten()
                for i in range(out.numel())
            ]
        )
        num = torch.zeros_like(ana)
        base = [t.detach() for t in inputs]
        flat = x.detach().flatten()
        for j in range(flat.numel()):
            plus, minus = flat.clone(), flat.clone()
            plus[j] += eps
            minus[j] -= eps
            args_p, args_m = list(base), list(base)
            args_p[idx], args_m[idx] = plus.view_as(x), minus.view_as(x)
            num[:, j] = (fn(*args_p).flatten() - fn(*args_m).flatten()) / (2 * eps)
        worst = max(worst, (num - ana).abs().max().item())
        scale = max(scale, ana.abs().max().item())
    return worst, scale


def gradients():
    from torch.autograd import gradcheck

    from mincd_bench.geometry.chamfer import chamfer_distance
    from mincd_bench.geometry.declarative_pnp import declarative_pnp
    from mincd_bench.geometry.epnp import solve_pnp
    from mincd_bench.geometry.reprojection import reprojection_derivatives
    from mincd_bench.geometry.se3 import se3_exp, so3_log
    from mincd_bench.geometry.sinkhorn import log_sinkhorn

    rows = []

    def record(name, wrt, fn, inputs, **kw):
        ok = gradcheck(fn, tuple(t.detach().clone().requires_grad_() for t in inputs), **kw)
        err, scale = _fd_error(fn, inputs)
        rows.append(
            {
                "layer": name,
                "wrt": wrt,
                "gradcheck": bool(ok),
                "max_abs_error": err,
                "max_abs_jacobian": scale,
            }
        )

    p, u, _ = problems(2, 7, noise=2.0, seed=20)
    w = 0.5 + torch.rand(2, 7, generator=torch.Generator().manual_seed(21), dtype=torch.float64)
    tol = dict(eps=1e-6, atol=1e-6, rtol=1e-5)
    record(
        "EPnP+LM",
        "points, pixels, weights",
        lambda a, b, c: solve_pnp(a, b, K, c, xtol=1e-13).cloud_to_camera,
        (p, u, w),
        **tol,
    )
    record(
        "EPnP+LM, Huber 3 px",
        "points, pixels, weights",
        lambda a, b, c: solve_pnp(a, b, K, c, huber=3.0, xtol=1e-13).cloud_to_camera,
        (p, u, w),
        **tol,
    )

    pp, uu, gt = problems(2, 6, noise=2.0, seed=22)
    perm = torch.randperm(6, generator=torch.Generator().manual_seed(23))
    wm = torch.zeros(2, 6, 6, dtype=torch.float64)
    wm[:, torch.arange(6), perm] = 0.8 / 6
    wm = (
        wm
        + 0.2
        * torch.rand(2, 6, 6, generator=torch.Generator().manual_seed(24), dtype=torch.float64)
        / 36
    )
    start = se3_exp(torch.full((2, 6), 0.01, dtype=torch.float64)) @ gt
    record(
        "declarative PnP",
        "weights",
        lambda a: (
            declarative_pnp(
                a, uu[:, perm], pp, K, start=start, max_jacobian_norm=None, xtol=1e-13
            ).cloud_to_camera
        ),
        (wm,),
        **tol,
    )

    scores = torch.randn(1, 3, 4, generator=torch.Generator().manual_seed(25), dtype=torch.float64)
    record(
        "Sinkhorn (dustbin)",
        "scores, dustbin",
        lambda s, a: log_sinkhorn(s, iterations=15, temperature=0.7, dustbin=a),
        (scores, torch.tensor(0.3, dtype=torch.float64)),
    )
    x = torch.randn(2, 6, 3, generator=torch.Generator().manual_seed(26), dtype=torch.float64)
    y = torch.randn(2, 7, 3, generator=torch.Generator().manual_seed(27), dtype=torch.float64)
    record(
        "Chamfer (squared, mean)", "x, y", lambda a, b: chamfer_distance(a, b, chunk_size=2), (x, y)
    )
    record(
        "Chamfer (unsquared, sum, truncated)",
        "x, y",
        lambda a, b: chamfer_distance(
            a, b, squared=False, reduction="sum", truncation=1.2, chunk_size=3
        ),
        (x, y),
    )
    omega = torch.tensor([[1e-7, 0.0, 0.0], [0.0, 0.0, math.pi - 1e-3]], dtype=torch.float64)
    record(
        "se3_exp (at ~0 and ~pi)",
        "twist",
        lambda xi: se3_exp(xi),
        (torch.cat([omega, torch.ones(2, 3, dtype=torch.float64)], -1),),
    )
    record(
        "so3_log (at ~0 and ~pi)",
        "rotation",
        lambda r: so3_log(r),
        (se3_exp(torch.cat([omega, torch.zeros(2, 3, dtype=torch.float64)], -1))[:, :3, :3],),
    )

    # implicit gradient vs autograd through 40 unrolled Gauss-Newton steps
    p1, u1, _ = problems(1, 10, noise=2.0, seed=28)
    w1 = (
        0.5 + torch.rand(1, 10, generator=torch.Generator().manual_seed(29), dtype=torch.float64)
    ).requires_grad_()
    p1 = p1.requires_grad_()
    target = torch.randn(4, 4, generator=torch.Generator().manual_seed(30), dtype=torch.float64)
    res = solve_pnp(p1, u1, K, w1, xtol=1e-13)
    implicit = torch.autograd.grad((res.cloud_to_camera * target).sum(), (p1, w1))
    t = se3_exp(torch.full((1, 6), 0.05, dtype=torch.float64)) @ res.cloud_to_camera.detach()
    for _ in range(40):
        g, h = reprojection_derivatives(t, p1, u1, K, w1, exact=False)
        t = se3_exp(-torch.linalg.solve(h, g)) @ t
    unrolled = torch.autograd.grad((t * target).sum(), (p1, w1))
    diff = max((a - b).abs().max().item() for a, b in zip(implicit, unrolled, strict=False))
    rows.append(
        {
            "layer": "EPnP+LM implicit vs 40 unrolled GN steps",
            "wrt": "points, weights",
            "gradcheck": None,
            "max_abs_error": diff,
            "max_abs_jacobian": max(b.abs().max().item() for b in unrolled),
        }
    )
    return rows


def speed_epnp(repeats):
    from mincd_bench.geometry.epnp import solve_pnp

    p, u, _ = problems(16, 1000, noise=1.0, seed=40)
    w = torch.rand(16, 1000, generator=torch.Generator().manual_seed(41), dtype=torch.float64)
    p32, u32, w32, k32 = p.float(), u.float(), w.float(), K.float()
    inputs = [t.clone().requires_grad_() for t in (p32, u32, w32)]

    def fwd():
        with torch.no_grad():
            solve_pnp(p32, u32, k32, w32)

    def fwd_bwd():
        res = solve_pnp(*inputs[:2], k32, inputs[2])
        res.cloud_to_camera.sum().backward()

    res = solve_pnp(p32, u32, k32, w32)
    return {
        "case": "EPnP+LM layer, B = 16, N = 1000 (float32 in)",
        "forward": timed(fwd, repeats),
        "forward_backward": timed(fwd_bwd, repeats),
        "opencv_epnp_loop": timed(lambda: opencv_loop(p, u, cv2.SOLVEPNP_EPNP), repeats),
        "opencv_iterative_loop": timed(lambda: opencv_loop(p, u, cv2.SOLVEPNP_ITERATIVE), repeats),
        "lm_iterations_mean": res.iterations.double().mean().item(),
    }


def speed_declarative(repeats, b=4, n=500):
    from mincd_bench.geometry.declarative_pnp import declarative_pnp, pixels_to_bearings
    from mincd_bench.geometry.sinkhorn import sinkhorn

    p, u, gt = problems(b, n, noise=1.0, seed=50)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(51))
    u = u[:, perm]
    # soft matches: Sinkhorn over noisy similarities that favour the true pairs
    scores = torch.randn(b, n, n, generator=torch.Generator().manual_seed(52), dtype=torch.float64)
    scores[:, torch.arange(n), perm] += 8.0
    w = sinkhorn(scores.float(), iterations=50)
    u32, p32, k32 = u.float(), p.float(), K.float()
    wg = w.clone().requires_grad_()

    def fwd():
        with torch.no_grad():
            declarative_pnp(w, u32, p32, k32)

    def fwd_bwd():
        declarative_pnp(wg, u32, p32, k32).cloud_to_camera.sum().backward()

    bearings = pixels_to_bearings(u, K)
    k_top = min(1000, round(1.5 * n))
    vals, flat = torch.topk(w.double().flatten(1), k_top, dim=1)

    def opencv():
        for i in range(b):
            rows, cols = flat[i] // n, flat[i] % n
            img = (bearings[i, rows, :2] / bearings[i, rows, 2:]).numpy()
            cv2.setRNGSeed(0)
            cv2.solvePnPRansac(
                p[i, cols].numpy(),
                img,
                np.eye(3),
                None,
                iterationsCount=1000,
                reprojectionError=0.01,
                confidence=0.99,
                flags=cv2.SOLVEPNP_P3P,
            )

    res = declarative_pnp(w, u32, p32, k32)
    rot, trans = errors(res.cloud_to_camera.double(), gt)
    start_rot, start_trans = errors(
        declarative_pnp(w, u32, p32, k32, max_iterations=0).cloud_to_camera.double(), gt
    )
    return {
        "case": f"declarative layer, B = {b}, m = n = {n} (float32 in)",
        "forward": timed(fwd, repeats),
        "forward_backward": timed(fwd_bwd, repeats),
        "opencv_ransac_loop": timed(opencv, repeats),
        "lm_iterations_mean": res.iterations.double().mean().item(),
        "median_rot_deg": rot.median().item(),
        "median_trans_cm": 100 * trans.median().item(),
        "start_median_rot_deg": start_rot.median().item(),
        "start_median_trans_cm": 100 * start_trans.median().item(),
    }


def _chamfer_child(chunk: int, repeats: int) -> dict:
    """Runs in a fresh process: timing and peak-RSS increase of one Chamfer fwd+bwd on 2048 x
    2048."""
    from mincd_bench.geometry.chamfer import chamfer_distance

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(60)
    x = torch.rand(1, 2048, 3, generator=g)
    y = torch.rand(1, 2048, 3, generator=g)
    xs, ys = x.clone().requires_grad_(), y.clone().requires_grad_()

    def fwd():
        with torch.no_grad():
            chamfer_distance(x, y, chunk_size=chunk)

    def fwd_bwd():
        chamfer_distance(xs, ys, chunk_size=chunk).sum().backward()

    # peak first (no earlier large allocation to reuse): a tiny warm-up loads the kernels, then
    # the peak RSS is reset and one forward+backward runs; the parent sets MALLOC_MMAP_THRESHOLD_
    # so that every large buffer is its own mapping and RSS follows the live tensors
    chamfer_distance(x[:, :16], y[:, :16], chunk_size=chunk)
    out = {"chunk_size": chunk}
    rss = _rss_kib()
    if _reset_peak():
        fwd_bwd()
        out["peak_rss_increase_mib"] = (_peak_kib() - rss) / 1024
        out["peak_method"] = (
            "VmHWM after resetting it (/proc/self/clear_refs) minus VmRSS before, glibc mmap "
            "threshold 64 KiB"
        )
    out["forward"] = timed(fwd, repeats)
    out["forward_backward"] = timed(fwd_bwd, repeats)
    return out


def speed_chamfer(repeats):
    from scipy.spatial import cKDTree

    rows = []
    for chunk in (256, 1024, 2048):
        env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536"}
        proc = subprocess.run(
            [sys.executable, __file__, "--chamfer-child", str(chunk), "--repeats", str(repeats)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env=env,
        )
        line = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
        if proc.returncode != 0 or not line:
            sys.stderr.write(proc.stderr[-3000:])
            raise SystemExit("chamfer child failed")
        rows.append(json.loads(line[0][7:]))
    g = torch.Generator().manual_seed(60)
    x = torch.rand(2048, 3, generator=g).numpy()
    y = torch.rand(2048, 3, generator=g).numpy()

    def kdtree():
        d1, _ = cKDTree(y).query(x)
        d2, _ = cKDTree(x).query(y)
        return (d1**2).mean() + (d2**2).mean()

    return {
        "case": "Chamfer 2048 x 2048, 3D, float32",
        "ours": rows,
        "scipy_kdtree_forward": timed(kdtree, repeats),
        "dense_matrix_mib": 2048 * 2048 * 4 / 2**20,
    }


def _rss_kib():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _peak_kib():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0


def _reset_peak() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


# ----------------------------------------------------------------------------------------------
# report


def markdown(res: dict) -> str:
    m = res["meta"]
    lines = [
        "# PnP layers benchmark",
        "",
        f"Machine: {m['machine']}, {m['cpus']} CPUs (shared; load average {m['load_average']:.1f} "
        f"at start), torch {m['torch']} with {m['threads']} thread, OpenCV {m['opencv']}, "
        f"{m['date']}, allocator: {m.get('allocator', 'not recorded')}. Synthetic problems: "
        f"K = 585/585/320/240, 640x480, points 1-5 m in front, "
        f"random rotation (up to pi) and translation.",
        "",
        "## Accuracy (N = 100, 1 px noise)",
        "",
        "| method | outliers | robust kernel | median rot (deg) | median trans (cm) | p90 rot "
        "(deg) | p90 trans (cm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res["accuracy"]:
        lines.append(
            f"| {r['method']} | {100 * r['outliers']:.0f} % | {r['kernel']} | "
            f"{r['median_rot_deg']:.4f} | {r['median_trans_cm']:.3f} | {r['p90_rot_deg']:.4f} | "
            f"{r['p90_trans_cm']:.3f} |"
        )
    lines += [
        "",
        f"{res['accuracy'][0]['problems']} problems per row; OpenCV's solvePnP has no robust "
        f"kernel, so its outlier rows use none.",
        "",
        "## Noise-free recovery (solve_pnp, uniform weights)",
        "",
        "| N | planar | problems | max rot error (rad) | max trans error (m) | converged |",
        "|---|---|---|---|---|---|",
    ]
    for r in res["recovery"]:
        lines.append(
            f"| {r['n']} | {'yes' if r['planar'] else 'no'} | {r['problems']} | "
            f"{r['max_rot_rad']:.1e} | {r['max_trans_m']:.1e} | {100 * r['converged_share']:.0f} % "
            f"|"
        )
    lines += [
        "",
        "## Gradients (float64; analytic vs central differences, eps = 1e-6)",
        "",
        "| layer | w.r.t. | torch gradcheck | max abs error | max abs Jacobian entry |",
        "|---|---|---|---|---|",
    ]
    for r in res["gradients"]:
        gc = "-" if r["gradcheck"] is None else ("pass" if r["gradcheck"] else "FAIL")
        lines.append(
            f"| {r['layer']} | {r['wrt']} | {gc} | {r['max_abs_error']:.1e} | "
            f"{r['max_abs_jacobian']:.2e} |"
        )
    lines += [
        "",
        "## Speed (median; wall-clock and process CPU time, ms)",
        "",
        "| case | ours forward | ours forward+backward | OpenCV / SciPy per-sample loop (forward) "
        "|",
        "|---|---|---|---|",
    ]
    e = res["speed"]["epnp"]
    lines.append(
        f"| {e['case']}, {e['lm_iterations_mean']:.1f} LM iterations | {_t(e['forward'])} | "
        f"{_t(e['forward_backward'])} | EPNP {_t(e['opencv_epnp_loop'])}; ITERATIVE "
        f"{_t(e['opencv_iterative_loop'])} |"
    )
    d = res["speed"]["declarative"]
    lines.append(
        f"| {d['case']}, {d['lm_iterations_mean']:.1f} LM iterations | {_t(d['forward'])} | "
        f"{_t(d['forward_backward'])} | solvePnPRansac (P3P, 1000 it.) "
        f"{_t(d['opencv_ransac_loop'])} |"
    )
    c = res["speed"]["chamfer"]
    for r in c["ours"]:
        peak = (
            f", peak RSS +{r['peak_rss_increase_mib']:.1f} MiB"
            if "peak_rss_increase_mib" in r
            else ""
        )
        lines.append(
            f"| {c['case']}, chunk {r['chunk_size']}{peak} | {_t(r['forward'])} | "
            f"{_t(r['forward_backward'])} | SciPy cKDTree {_t(c['scipy_kdtree_forward'])} |"
        )
    lines += [
        "",
        f"Target for the EPnP layer: forward+backward under 100 ms. The dense 2048 x 2048 float32 "
        f"distance matrix alone is {c['dense_matrix_mib']:.0f} MiB; chunk 2048 is the unchunked "
        f"case. Peak memory: {c['ours'][0].get('peak_method', 'not available')}.",
        f"Declarative layer on Sinkhorn matches (about 78 % of each row's mass on the true match): "
        f"median error {d['median_rot_deg']:.3f} deg / {d['median_trans_cm']:.2f} cm at the "
        f"optimum of the soft angular cost, {d['start_median_rot_deg']:.3f} deg / "
        f"{d['start_median_trans_cm']:.2f} cm at its RANSAC start: the spread-out mass pulls all "
        f"bearings toward the image centre, which the cost trades against depth.",
        "",
    ]
    return "\n".join(lines)


def _t(t):
    return f"{t['wall_ms']:.1f} (CPU {t['cpu_ms']:.1f})"


def versions(before: str, rounds: int, repeats: int) -> dict:
    """The EPnP+LM speed of revision ``before`` and of this checkout, each in its own process (the
    revision's tree unpacked by ``git archive``), alternating ``rounds`` times so that the load
    falls on both; every child times OpenCV's loop beside its layer."""
    import tempfile

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from op_calls import unpack

    runs: dict[str, list[dict]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory(prefix="mincd-pnp-") as tmp:
        trees = {"before": unpack(before, Path(tmp)), "after": ROOT}
        for _ in range(rounds):
            for which, tree in trees.items():
                done = subprocess.run(
                    [sys.executable, str(Path(__file__).resolve()), "--epnp-child"]
                    + ["--repeats", str(repeats)],
                    env={**os.environ, "PYTHONPATH": str(tree)},
                    capture_output=True,
                    text=True,
                    check=True,
                )
                line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))
                runs[which].append(json.loads(line[len("RESULT ") :]))
    return {"before": before, "rounds": rounds, "repeats": repeats, "runs": runs}


def versions_markdown(res: dict) -> str:
    v, m = res["versions"], res["meta"]
    lines = [
        "# EPnP+LM layer: before and after",
        "",
        f"`python benchmarks/pnp.py --before {v['before']} --only-epnp`: B = 16, N = 1000 (float32 "
        f"in), torch with 1 thread, {m['cpus']} CPUs, load average {m['load_average']:.2f} at "
        f"start. Revision {v['before']} and this checkout alternate {v['rounds']} times, each in "
        f"its own process with OpenCV's per-sample EPNP loop (forward only) timed beside it; "
        f"medians of {v['repeats']} repeats, wall ms.",
        "",
        "| round | version | forward | forward+backward | OpenCV EPNP loop | ratio to OpenCV |",
        "|---|---|---|---|---|---|",
    ]
    ratios: dict[str, list[float]] = {"before": [], "after": []}
    for i in range(v["rounds"]):
        for which in ("before", "after"):
            r = v["runs"][which][i]
            ratio = r["forward_backward"]["wall_ms"] / r["opencv_epnp_loop"]["wall_ms"]
            ratios[which].append(ratio)
            lines.append(
                f"| {i + 1} | {which} | {r['forward']['wall_ms']:.1f} | "
                f"{r['forward_backward']['wall_ms']:.1f} | "
                f"{r['opencv_epnp_loop']['wall_ms']:.2f} | x{ratio:.1f} |"
            )
    speedup = [
        a["forward_backward"]["wall_ms"] / b["forward_backward"]["wall_ms"]
        for a, b in zip(v["runs"]["after"], v["runs"]["before"], strict=True)
    ]
    lines += [
        "",
        f"forward+backward, after / before per round: "
        f"{', '.join(f'{x:.2f}' for x in speedup)}; ratio to OpenCV's loop (target at most x8): "
        f"before median x{statistics.median(ratios['before']):.1f}, after median "
        f"x{statistics.median(ratios['after']):.1f}.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer problems and repeats")
    ap.add_argument("--chamfer-child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--epnp-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument(
        "--before",
        help="a git revision whose EPnP+LM layer is timed too, interleaved with this checkout's "
        "(each in its own process, alternating --rounds times)",
    )
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only-epnp", action="store_true", help="the EPnP+LM speed alone")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    from mincd_bench.processes import keep_freed_memory

    keep_freed_memory()  # as every CLI process (results/bench/allocator.md)
    torch.set_default_dtype(torch.float64)
    if args.chamfer_child:
        torch.set_default_dtype(torch.float32)
        print("RESULT " + json.dumps(_chamfer_child(args.chamfer_child, args.repeats)))
        return
    torch.set_num_threads(1)
    if args.epnp_child:
        print("RESULT " + json.dumps(speed_epnp(args.repeats)))
        return
    repeats = 3 if args.quick else args.repeats
    count = 50 if args.quick else 200
    meta = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "opencv": cv2.__version__,
        "threads": torch.get_num_threads(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "load_average": os.getloadavg()[0],
        "allocator": keep_freed_memory(),
    }
    out = {"meta": meta}
    t0 = time.perf_counter()
    if args.before:
        print(f"[bench] pnp EPnP+LM speed, {args.before} against this checkout ...", flush=True)
        out["versions"] = versions(args.before, args.rounds, repeats)
        (OUT / "pnp_versions.json").write_text(json.dumps(out, indent=2) + "\n")
        (OUT / "pnp_versions.md").write_text(versions_markdown(out))
        print(versions_markdown(out))
    if args.only_epnp:
        return
    for key, fn in (
        ("accuracy", lambda: accuracy(count)),
        ("recovery", lambda: recovery(100)),
        ("gradients", gradients),
    ):
        print(f"[bench] pnp {key} ...", flush=True)
        out[key] = fn()
    out["speed"] = {}
    for key, fn in (
        ("epnp", speed_epnp),
        ("declarative", speed_declarative),
        ("chamfer", speed_chamfer),
    ):
        print(f"[bench] pnp speed {key} ...", flush=True)
        out["speed"][key] = fn(repeats)
    meta["total_s"] = time.perf_counter() - t0
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "pnp.json").write_text(json.dumps(out, indent=2) + "\n")
    (OUT / "pnp.md").write_text(markdown(out))
    print(markdown(out))
    print(f"[bench] wrote {OUT / 'pnp.json'} and {OUT / 'pnp.md'} in {meta['total_s']:.0f} s")


if __name__ == "__main__":
    main()
