"""Table 8 for every method: MATR, +Diff. PnP, +BPnPNet and +MinCD-Net ->
results/bench/methods.{json,md}.

Per profile (default cpu and paper), in ONE process: the four methods are built as a training builds
them (``train.init``: the committed cpu trunk in the cpu profile, scratch in the paper profile) with
their own losses on from the first step (``FULL_LOSS``: the post-warm-up state), and trained on the
SAME batches of office's train pairs (the same points, collated once per kind of inputs: MATR's grey
image, or the paper's RGB and normals), interleaved (step k runs every method on batch k; the order
rotates per step). Timed per step: forward, losses, backward + Adam, and the variant's own sections
(EPnP, LM, RANSAC, Sinkhorn, keypoint detection, ...: the functions :data:`SECTIONS` names, wrapped
by timers; the time of a function is its own, without the sections it calls). Reported: the step's
median and spread (min, max, IQR), the ratio to MATR's median (``ratio = step_ms / matr step_ms``)
with a 95 % bootstrap interval over the paired steps (step k of a method and step k of MATR ran on
the same batch back to back: the pairs are resampled, :mod:`mincd_bench.bench.reporting.paired`),
the verdict against the paper's ratio (met / met within noise / missed within noise / not met), the
extra parameters, the peak memory, and the split of each variant's extra time (variant - MATR). The
cpu profile times 30 steps a method by default: with 6, the interval of a ratio was wider than the
gaps between the methods.

Post-warm-up state, made explicit:

- correspondences present: the cpu profile's trunk returns MATR's own fine matches; the paper
  profile has no trunk (a scratch model matches nothing useful), so its outputs' correspondences are
  replaced by the batch's GT pixel-point pairs, scored by the model's fine features
  (``0.5 (cos + 1)``, differentiable: what the matcher hands the variants), "GT-seeded"
  (``--correspondences``);
- MinCD-Net's K_P: a trunk's or a scratch model's scores hardly pass s_th = e^-0.4, so K_P (and the
  pose head, L_Chamfer) would be empty. The benchmark sets s_th to the score quantile that keeps
  ``--kp-share`` (0.28: the paper's Table 5, ~8.4K of 30K points at e^-0.4) of the first batch's
  points;
- MinCD-Net's 2D keypoints: the detector caches per image and every train image has been seen in
  the warm-up epochs, so the cache is warmed on the benchmark's batches first; the detection time of
  an unseen image is reported apart (``detector_ms_uncached``).

Memory: on CUDA ``torch.cuda.max_memory_allocated`` around each method's steps in the timing
process; on the CPU the peak RSS of one subprocess per method (same batches, same steps), as the
process peak cannot be attributed to one of four models sharing a process. ``--before`` adds rows
with the cuts of this benchmark's issue switched off (the switches in :data:`BEFORE`), timed in the
same interleaving.

Usage: python benchmarks/methods.py [--profiles cpu,paper] [--steps 30] [--paper-steps 2]
                                    [--data synthetic] [--before cpu] [--device cpu] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from mincd_bench.bench.reporting.paired import paired_ratio  # noqa: E402
from mincd_bench.bench.running.step_timing import FULL_LOSS, METHODS, build_method, train_step  # noqa: E402
from mincd_bench.optim import adam  # noqa: E402

OUT = ROOT / "results" / "bench"
KP_SHARE = 0.28  # paper Table 5: ~8.4K learned 3D keypoints at s_th = e^-0.4 of 30K points
TRAIN_SCENE = "office"  # the batches: train pairs of office (only its train split is rendered)

# (module, attribute, label) per method: the functions whose own time makes up its split
SECTIONS = {
    "diffpnp": [
        ("mincd_bench.methods.diffpnp", "solve_pnp", "PnP layer: checks, implicit Newton step"),
        ("mincd_bench.geometry.epnp", "_epnp_best", "EPnP start"),
        ("mincd_bench.geometry.reprojection.ReprojectionProblem", "refine", "LM"),
    ],
    "bpnp": [
        ("mincd_bench.methods.bpnp", "select_keypoints", "keypoints"),
        ("mincd_bench.methods.bpnp", "log_sinkhorn", "Sinkhorn"),
        ("mincd_bench.geometry.sinkhorn", "_iteration", "Sinkhorn iterations"),
        ("mincd_bench.geometry.sinkhorn._FusedIterations", "backward", "Sinkhorn reverse pass"),
        ("mincd_bench.methods.bpnp", "pixel_point_distances", "GT matrix C"),
        ("mincd_bench.methods.bpnp", "declarative_pnp", "PnP layer: checks, Hessian"),
        ("mincd_bench.geometry.declarative_pnp", "_ransac_starts", "RANSAC start"),
        ("mincd_bench.geometry.declarative_pnp", "lm_on_se3", "LM"),
        (
            "mincd_bench.geometry.declarative_pnp.DeclarativePnPFunction",
            "backward",
            "implicit gradient",
        ),
    ],
    "mincd": [
        (
            "mincd_bench.methods.mincd.MinCDMethod",
            "keypoint_pixels",
            "2D keypoints (cached detector)",
        ),
        ("mincd_bench.methods.mincd", "keypoint_scores", "scores s_p"),
        ("mincd_bench.models.pose_head.PoseHead", "forward", "pose head"),
        ("mincd_bench.methods.mincd", "keypoint_pixel_distances", "L_key mask"),
        ("mincd_bench.methods.mincd", "projected_chamfer_loss", "L_Chamfer"),
    ],
}
# the cuts of issue 12 item 2 switched off ("before"), per method they touch: config overrides, and
# keyword arguments given to a function while that method's "before" entry steps
BEFORE: dict[str, list[str]] = {"diffpnp": [], "bpnp": ["bpnp.sinkhorn_backward=checkpoint"]}
BEFORE_KWARGS = [
    ("mincd_bench.geometry.reprojection", "lm_on_se3", {"reuse_derivatives": False}),
    ("mincd_bench.geometry.declarative_pnp", "lm_on_se3", {"reuse_derivatives": False}),
]
CUTS = [
    "+BPnPNet: Sinkhorn's backward by a hand-written reverse pass (`bpnp.sinkhorn_backward: "
    "fused`; before: `checkpoint`, torch.utils.checkpoint per iteration); the same gradient to "
    "rounding, the same O(m n) memory",
    "+Diff. PnP and +BPnPNet: LM reuses the derivatives after an iteration that accepted "
    "no step (`lm_on_se3(reuse_derivatives=True)`; before: recomputed); the same result bit for "
    "bit",
]


class Sections:
    """Exclusive wall time per label of wrapped functions; a call made inside autograd's backward
    counts under ``label (backward)``. ``Sections.install(specs)`` wraps, ``uninstall()``
    restores."""

    def __init__(self):
        self.totals: dict[str, float] = {}
        self._stack: list[float] = []
        self._saved: list[tuple[object, str, object]] = []

    def reset(self) -> dict[str, float]:
        out, self.totals = self.totals, {}
        return out

    def install(self, specs) -> None:
        import torch

        for module, attr, label in specs:
            owner = _resolve(module)
            original = owner.__dict__[attr] if isinstance(owner, type) else getattr(owner, attr)
            func = original.__func__ if isinstance(original, staticmethod) else original

            def timed(*args, _f=func, _label=label, **kwargs):
                name = _label + (" (backward)" if torch._C._current_graph_task_id() != -1 else "")
                self._stack.append(0.0)
                t = time.perf_counter()
                try:
                    return _f(*args, **kwargs)
                finally:
                    dt = time.perf_counter() - t
                    inner = self._stack.pop()
                    self.totals[name] = self.totals.get(name, 0.0) + dt - inner
                    if self._stack:
                        self._stack[-1] += dt

            setattr(
                owner, attr, staticmethod(timed) if isinstance(original, staticmethod) else timed
            )
            self._saved.append((owner, attr, original))

    def uninstall(self) -> None:
        for owner, attr, original in reversed(self._saved):
            setattr(owner, attr, original)
        self._saved.clear()


class before_kwargs:
    """While active, the functions of :data:`BEFORE_KWARGS` get their "before" keyword arguments."""

    def __enter__(self):
        import functools

        self._saved = []
        for module, attr, kwargs in BEFORE_KWARGS:
            owner = _resolve(module)
            self._saved.append((owner, attr, getattr(owner, attr)))
            setattr(owner, attr, functools.partial(getattr(owner, attr), **kwargs))
        return self

    def __exit__(self, *exc):
        for owner, attr, original in reversed(self._saved):
            setattr(owner, attr, original)


def _resolve(path: str):
    try:
        return importlib.import_module(path)
    except ImportError:
        module, name = path.rsplit(".", 1)
        return getattr(importlib.import_module(module), name)


def gt_seeded(outputs, batch):
    """Each output's correspondences replaced by the batch's GT pixel-point pairs, scored (with
    gradient) by the output's fine features as MATR's matcher scores its matches."""
    out = []
    for i, o in enumerate(outputs):
        pixels = batch.corr_pixels[i].to(o.img_feats_f.device)
        pt_idx = batch.corr_indices[i].to(o.img_feats_f.device)
        c, _, width = o.img_feats_f.shape
        pix_idx = pixels[:, 1] * width + pixels[:, 0]
        scores = 0.5 * (
            (o.img_feats_f.reshape(c, -1)[:, pix_idx].t() * o.pcd_feats_f[pt_idx]).sum(-1) + 1.0
        )
        points = batch.points[i]
        out.append(
            dataclasses.replace(
                o,
                corr_pixels=pixels.to(points.dtype),
                corr_points=points[pt_idx],
                corr_pixel_indices=pix_idx,
                corr_point_indices=pt_idx,
                corr_scores=scores,
            )
        )
    return out


def calibrate_keypoints(model, batch, hook, share: float) -> tuple[float, int]:
    """Makes MinCD-Net's K_P hold ``share`` of the cloud: s_th = the score quantile that ``2 share``
    of ``batch``'s first cloud passes, and K_P capped (``mincd.max_keypoints_3d``, evenly strided)
    at ``share`` of it, so that the count stays put while training moves the scores."""
    import torch

    with torch.no_grad():
        outputs = model(batch)
        outputs = hook(outputs, batch) if hook else outputs
        model._state_cache = None
        scores = model.keypoint_state(outputs[0], batch, 0, with_pose=False).scores
        model._state_cache = None
    threshold = float(torch.quantile(scores.double(), max(0.0, 1.0 - 2 * share)))
    cap = max(1, round(share * scores.numel()))
    model.cfg.mincd.score_threshold = threshold
    model.cfg.mincd.max_keypoints_3d = cap
    return threshold, cap


# ----------------------------------------------------------------------------- child processes


def _setup(
    profile: str,
    data: str,
    entries: list[tuple[str, str, list[str]]],
    n_batches: int,
    corr: str,
    kp_share: float,
    device: str,
):
    """Data, models (one per entry) and the collated batches; the models are in their post-warm-up
    state."""
    import torch
    from lightning.fabric.utilities.apply_func import move_data_to_device

    from mincd_bench.config import load_config
    from mincd_bench.data.datamodule import I2PDataModule
    from mincd_bench.data.inputs import inputs_of
    from mincd_bench.models.trunk import init_path

    base = load_config(profile, FULL_LOSS)

    def datamodule(cfg):
        dm = I2PDataModule(
            cfg, data, train_scenes=[TRAIN_SCENE], seed=0, splits=("train",)
        )  # renders (the stand-in) and reads only what it trains on
        dm.prepare_data()
        dm.setup("fit")
        return dm

    dm = datamodule(base)
    seeded = corr == "gt" or (corr == "auto" and init_path(base) is None)
    hook = gt_seeded if seeded else None
    models, info = {}, {}
    dev = torch.device(device)
    for name, method, overrides in entries:
        cfg = load_config(profile, FULL_LOSS + overrides)
        models[name] = build_method(method, cfg, dm, OUT / "cache").to(dev).train()
        info[name] = {
            "method": method,
            "overrides": overrides,
            "params": sum(p.numel() for p in models[name].parameters()),
        }
    # the same pairs, points and augmentation for every method (the loader's order and each
    # sample's randomness depend on the seed only), collated once per kind of inputs: MATR's
    # grey image, or the paper's RGB and normals (+MinCD-Net, MATR+SN)
    kinds = {name: inputs_of(models[name].cfg) for name in models}
    collated = {}
    for kind in dict.fromkeys(kinds.values()):
        first = next(name for name in models if kinds[name] == kind)
        kind_dm = dm if kind == inputs_of(dm.cfg) else datamodule(models[first].cfg)
        kind_dm.set_sample_transform(models[first].sample_transform())
        torch.manual_seed(0)
        it = iter(kind_dm.train_dataloader())
        collated[kind] = [move_data_to_device(next(it), dev) for _ in range(n_batches)]
    batches = {name: collated[kinds[name]] for name in models}
    any_batches = next(iter(collated.values()))  # the same pairs and points in every kind
    for name, method, _ in entries:
        if method != "mincd":
            continue
        m = models[name]
        info[name]["score_threshold"], info[name]["max_keypoints_3d"] = calibrate_keypoints(
            m, batches[name][0], hook, kp_share
        )
        det, t = m.detector(), time.perf_counter()
        # every train image was seen in the warm-up epochs: the detector's cache has it
        for b in batches[name]:
            for img in b.image_u8:
                det(img.cpu().numpy())
        info[name]["detector_ms_uncached"] = (
            1000 * (time.perf_counter() - t) / sum(b.size for b in batches[name])
        )
    meta = {
        "gt_seeded": seeded,
        "train_init": str(base.train.init),
        "points_in_batch": int(any_batches[0].points[0].shape[0]),
        "image_size": list(base.data.image_size),
        "gt_pairs": [int(b.corr_indices[0].numel()) for b in any_batches],
        "inputs": kinds,
        "threads": torch.get_num_threads(),
    }
    return models, batches, hook, info, meta


def timing(
    profile: str, data: str, entries, steps: int, corr: str, kp_share: float, device: str
) -> dict:
    """Interleaved timing of every entry on the same batches (1 warm-up step + ``steps``)."""
    import torch

    models, batches, hook, info, meta = _setup(
        profile, data, entries, steps + 1, corr, kp_share, device
    )
    opts = {name: adam(m.parameters(), lr=1e-4) for name, m in models.items()}
    cuda = torch.device(device).type == "cuda"
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    sections = Sections()
    sections.install([s for _, method, _ in entries for s in SECTIONS.get(method, [])])
    names = [e[0] for e in entries]
    runs = {name: [] for name in names}
    peaks = {name: 0 for name in names}
    for k in range(steps + 1):
        order = (
            names[k % len(names) :] + names[: k % len(names)]
        )  # rotate: no method always runs first
        for name in order:
            batch = batches[name][k]
            if cuda:
                torch.cuda.reset_peak_memory_stats()
            sections.reset()
            if name.endswith("@before"):
                with before_kwargs():
                    r = train_step(models[name], opts[name], batch, sync, hook)
            else:
                r = train_step(models[name], opts[name], batch, sync, hook)
            r["sections"] = sections.reset()
            if cuda:
                peaks[name] = max(peaks[name], torch.cuda.max_memory_allocated())
            if k > 0:  # the first step warms up allocators and caches
                runs[name].append(r)
    sections.uninstall()
    out = {}
    for name in names:
        out[name] = {**info[name], "steps": runs[name]}
        if cuda:
            out[name]["peak_memory_mb"] = peaks[name] / 2**20
    return {"meta": meta, "entries": out}


def memory(profile: str, data: str, entry, steps: int, corr: str, kp_share: float) -> dict:
    """Peak RSS (MiB) of a process that builds one entry and trains it ``steps`` steps on the
    timing's first batches."""
    models, batches, hook, _, _ = _setup(profile, data, [entry], steps, corr, kp_share, "cpu")
    model = models[entry[0]]
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    opt = adam(model.parameters(), lr=1e-4)
    for batch in batches[entry[0]]:
        train_step(model, opt, batch, outputs_hook=hook)
    return {
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "setup_rss_mib": before,
    }


# ----------------------------------------------------------------------------- summary


def summarise(profile: str, timed: dict, mem: dict[str, dict], device: str) -> dict:
    """Per entry: the Table 8 fields plus spread, ratio, extras and the split of the extra time."""
    entries = timed["entries"]
    matr = entries["matr"]

    def med(runs, key):
        return 1000 * statistics.median(r[key] for r in runs)

    matr_ms = med(matr["steps"], "step_s")
    out = {}
    for name, e in entries.items():
        steps = [1000 * r["step_s"] for r in e["steps"]]
        q = statistics.quantiles(steps, n=4) if len(steps) > 1 else [steps[0]] * 3
        row = {
            "train_step_ms": statistics.median(steps),
            "step_min_ms": min(steps),
            "step_max_ms": max(steps),
            "step_iqr_ms": q[2] - q[0],
            "steps_timed": len(steps),
            "step_all_ms": steps,
            "forward_ms": med(e["steps"], "forward_s"),
            "losses_ms": med(e["steps"], "losses_s"),
            "backward_ms": med(e["steps"], "backward_s"),
            "params": e["params"],
            "correspondences": statistics.median(
                c for r in e["steps"] for c in r["correspondences"]
            ),
            "method": e["method"],
            "overrides": e["overrides"],
        }
        row["ratio"] = row["train_step_ms"] / matr_ms
        # paired by step: the same batch, run back to back (a "before" entry is also paired with its
        # "after")
        paired = paired_ratio(steps, [1000 * r["step_s"] for r in matr["steps"]])
        row["ratio_interval"] = paired.to_dict()
        target = TARGETS.get(e["method"])
        if target is not None and name == e["method"]:
            row["target_ratio"], row["verdict"] = target, paired.verdict(target)
        if name.endswith("@before"):
            after = entries[name.partition("@")[0]]
            row["after_over_before"] = paired_ratio(
                [1000 * r["step_s"] for r in after["steps"]], steps
            ).to_dict()
        row["extra_step_ms"] = row["train_step_ms"] - matr_ms
        row["extra_params"] = e["params"] - matr["params"]
        for key in ("score_threshold", "max_keypoints_3d", "detector_ms_uncached"):
            if key in e:
                row[key] = e[key]
        last = e["steps"][-1]["losses"]
        for key in ("pnp_valid", "bpnp_valid", "bpnp_keypoints", "keypoints_2d", "keypoints_3d"):
            if key in last:
                row[key] = statistics.median(r["losses"][key] for r in e["steps"])
        labels = sorted({lab for r in e["steps"] for lab in r["sections"]})
        split = {
            lab: 1000 * statistics.median(r["sections"].get(lab, 0.0) for r in e["steps"])
            for lab in labels
        }
        if e["method"] != "matr":
            # the rest of the extra: the forward / losses / backward phases minus the timed sections
            fwd_bwd = {
                "forward": row["forward_ms"] - med(matr["steps"], "forward_s"),
                "losses": row["losses_ms"] - med(matr["steps"], "losses_s"),
                "backward": row["backward_ms"] - med(matr["steps"], "backward_s"),
            }
            in_bwd = sum(v for k, v in split.items() if k.endswith("(backward)"))
            in_fwd = sum(v for k, v in split.items() if not k.endswith("(backward)"))
            split["other, losses phase (by difference)"] = (
                fwd_bwd["losses"] + fwd_bwd["forward"] - in_fwd
            )
            split["other, backward + Adam (by difference)"] = fwd_bwd["backward"] - in_bwd
            row["split_ms"] = split
        if name in mem:
            row.update(mem[name])
        if "peak_memory_mb" in e:
            row["peak_memory_mb"], row["memory_kind"] = (
                e["peak_memory_mb"],
                "cuda max_memory_allocated",
            )
        elif "peak_rss_mib" in row:
            row["peak_memory_mb"], row["memory_kind"] = (
                row["peak_rss_mib"],
                "peak RSS of a process running it alone",
            )
        row["device"] = f"{'CUDA' if device.startswith('cuda') else 'CPU'} x{os.cpu_count()}, " + (
            "GPU memory" if device.startswith("cuda") else "peak RSS"
        )
        out[name] = row
    mm = out["matr"].get("peak_memory_mb")
    for row in out.values():
        if mm is not None and row.get("peak_memory_mb") is not None:
            row["extra_peak_memory_mb"] = row["peak_memory_mb"] - mm
    return out


PAPER = {
    "matr": (127, 28.2, 7532),
    "diffpnp": (152, 28.2, 7852),
    "bpnp": (141, 30.8, 8242),
    "mincd": (148, 31.4, 8353),
}
# the paper's ratios to MATR (Table 8), the targets of the cpu profile: x1.20 / x1.11 / x1.17
TARGETS = {m: round(PAPER[m][0] / PAPER["matr"][0], 2) for m in ("diffpnp", "bpnp", "mincd")}
NAMES = {"matr": "MATR", "diffpnp": "+Diff. PnP", "bpnp": "+BPnPNet", "mincd": "+MinCD-Net"}


def label(name: str) -> str:
    method, _, tag = name.partition("@")
    return NAMES.get(method, method) + (" (before the cuts)" if tag == "before" else "")


def markdown(body: dict) -> str:
    meta = body["meta"]
    lines = [
        "# Table 8 for every method (training step)",
        "",
        f"Machine: {meta['machine']}, {meta['cpus']} CPUs, torch {meta['torch']}, device "
        f"{meta['device']}, {meta['date']}. Data: {meta['data']}, the train pairs of "
        f"{meta.get('train', 'every scene')}. Load while measuring: "
        f"{meta['load']}. Allocator: {meta.get('allocator', 'not recorded')}.",
        "",
        "Each profile: the four methods in one process, trained on the same batches, interleaved "
        "(order rotated per step), own losses on (post-warm-up); median of the timed steps after "
        "one warm-up step. ratio = step / MATR's step, [95 % bootstrap interval over the paired "
        "steps]; target: at most the paper's ratio, met only where the whole interval is at or "
        "below it (met / met within noise / missed within noise / not met). Paper (RTX 3080): 127 "
        "/ 152 / 141 / 148 ms = x1.00 / x1.20 / x1.11 / x1.17.",
        "",
    ]
    for profile, prof in body["profiles"].items():
        pm = prof["meta"]
        lines += [
            f"## Profile `{profile}`",
            "",
            f"Image {pm['image_size'][0]}x{pm['image_size'][1]}, {pm['points_in_batch']} points, "
            f"train.init `{pm['train_init']}`, correspondences: "
            + (
                "GT-seeded (the batch's GT pairs scored by the model's features)"
                if pm["gt_seeded"]
                else "the model's own fine matches"
            )
            + f"; {pm['threads']} torch threads.",
            "",
            "| method | step (ms) median | min-max (IQR) | steps | ratio to MATR [95 %] | paper "
            "ratio | target | params (M) | extra params (M) | peak memory (MiB) | extra peak (MiB) "
            "| corr. |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name, r in prof["rows"].items():
            paper = PAPER.get(r["method"])
            pr = f"x{paper[0] / PAPER['matr'][0]:.2f}" if paper and name == r["method"] else "-"
            mem = f"{r['peak_memory_mb']:.0f}" if r.get("peak_memory_mb") is not None else "-"
            extra_mem = (
                f"{r['extra_peak_memory_mb']:+.0f}"
                if r.get("extra_peak_memory_mb") is not None
                else "-"
            )
            ratio = _interval_text(r["ratio_interval"]) if name != "matr" else "x1.00"
            lines.append(
                f"| {label(name)} | {r['train_step_ms']:.0f} | {r['step_min_ms']:.0f}-"
                f"{r['step_max_ms']:.0f} ({r['step_iqr_ms']:.0f}) | {r['steps_timed']} | {ratio} | "
                f"{pr} | {r.get('verdict', '-')} | {r['params'] / 1e6:.3f} | "
                f"{r['extra_params'] / 1e6:+.3f} | {mem} | {extra_mem} | "
                f"{r['correspondences']:.0f} |"
            )
        pairs = [(n, n.partition("@")[0]) for n in prof["rows"] if n.endswith("@before")]
        if pairs:
            lines += [
                "",
                "Before / after the cuts, side by side in this run: "
                + "; ".join(
                    f"{label(a)} x{prof['rows'][b]['ratio']:.2f} -> "
                    f"x{prof['rows'][a]['ratio']:.2f} (extra "
                    f"{prof['rows'][b]['extra_step_ms']:.0f} -> "
                    f"{prof['rows'][a]['extra_step_ms']:.0f} ms; after / before "
                    f"{_interval_text(prof['rows'][b]['after_over_before'])})"
                    for b, a in pairs
                )
                + ".",
            ]
        lines += [
            "",
            "Where each variant's extra time goes (ms per step, medians; share of its extra time "
            "over MATR):",
            "",
        ]
        for name, r in prof["rows"].items():
            if "split_ms" not in r:
                continue
            extra = r["extra_step_ms"]
            parts = sorted(r["split_ms"].items(), key=lambda kv: -kv[1])
            cells = ", ".join(
                f"{lab} {v:.1f} ({100 * v / extra:.0f} %)" if extra > 0 else f"{lab} {v:.1f}"
                for lab, v in parts
                if abs(v) >= 0.05
            )
            lines.append(f"- {label(name)}: extra {extra:.1f} ms: {cells}.")
        notes = []
        for name, r in prof["rows"].items():
            if r["method"] == "mincd":
                notes.append(
                    f"{label(name)}: s_th set to {r['score_threshold']:.4f}, K_P capped at "
                    f"{r['max_keypoints_3d']} (K_P = {r.get('keypoints_3d', 0):.0f} of "
                    f"{pm['points_in_batch']} points, 2D keypoints "
                    f"{r.get('keypoints_2d', 0):.0f}); detector on an unseen image "
                    f"{r['detector_ms_uncached']:.1f} ms (cached in the steps timed)."
                )
            if r["method"] == "bpnp":
                notes.append(
                    f"{label(name)}: {r.get('bpnp_keypoints', 0):.0f} keypoints per side, "
                    f"converged share {r.get('bpnp_valid', 0):.2f}."
                )
            if r["method"] == "diffpnp":
                notes.append(f"{label(name)}: converged share {r.get('pnp_valid', 0):.2f}.")
        lines += [""] + [f"- {n}" for n in notes] + [""]
    lines += [
        'Cuts ("before the cuts" rows: these switched off, timed in the same interleaving):',
        "",
    ]
    lines += [f"- {c}" for c in CUTS] + ["", f"Memory: {body['meta']['memory']}", ""]
    return "\n".join(lines)


def _interval_text(d: dict) -> str:
    """``x1.23 [1.10, 1.31]`` from a :class:`~mincd_bench.bench.reporting.paired.PairedRatio`
    dict."""
    if d["low"] is None:
        return f"x{d['ratio']:.2f} [n = {d['pairs']}: no interval]"
    return f"x{d['ratio']:.2f} [{d['low']:.2f}, {d['high']:.2f}]"


def machine_load() -> str:
    try:
        load = os.getloadavg()
    except OSError:
        return "unknown"
    busy = subprocess.run(
        ["pgrep", "-f", "mincd-bench pretrain"], capture_output=True, text=True
    ).stdout.split()
    return f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}" + (
        f"; a `mincd-bench pretrain` was running (pids {', '.join(busy)})"
        if busy
        else "; no pretraining running"
    )


def entries_for(profile: str, before: set[str]) -> list[tuple[str, str, list[str]]]:
    out = [(m, m, []) for m in METHODS]
    if profile in before:
        out += [(f"{m}@before", m, list(BEFORE[m])) for m in METHODS if m in BEFORE]
    return out


def _spawn(args, *extra) -> subprocess.Popen:
    cmd = [
        sys.executable,
        __file__,
        *extra,
        "--data",
        args.data,
        "--correspondences",
        args.correspondences,
        "--kp-share",
        str(args.kp_share),
        "--device",
        args.device,
        "--before",
        args.before,
        "--steps",
        str(args.steps),
        "--paper-steps",
        str(args.paper_steps),
    ]
    return subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "WANDB_MODE": "offline"},
    )


def _collect(proc: subprocess.Popen, what: str) -> dict:
    out, err = proc.communicate()
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not line:
        sys.stderr.write(err[-4000:])
        raise SystemExit(f"methods benchmark child ({what}) failed")
    return json.loads(line[0][7:])


def memory_steps(profile: str) -> int:
    """Steps a memory child trains (the peak is that of the first steps; the paper profile: one)."""
    return 1 if profile == "paper" else 2


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--profiles", default="cpu,paper")
    ap.add_argument(
        "--steps", type=int, default=30, help="timed steps per method (after one warm-up step)"
    )
    ap.add_argument("--paper-steps", type=int, default=2, help="timed steps in the paper profile")
    ap.add_argument(
        "--correspondences",
        default="auto",
        choices=("auto", "model", "gt"),
        help="auto: the model's own where train.init is a trunk, GT-seeded otherwise",
    )
    ap.add_argument(
        "--kp-share", type=float, default=KP_SHARE, help="share of the cloud MinCD-Net's K_P keeps"
    )
    ap.add_argument(
        "--before",
        default="cpu",
        help="profiles that also time the settings before the cuts ('' = none)",
    )
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--timing", help=argparse.SUPPRESS)
    ap.add_argument("--memory", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    from mincd_bench.processes import keep_freed_memory

    keep_freed_memory()  # as every CLI process (results/bench/allocator.md)
    before = set(filter(None, args.before.split(",")))

    def steps_of(profile):
        return args.paper_steps if profile == "paper" else args.steps

    if args.timing:  # child: interleaved timing of one profile
        res = timing(
            args.timing,
            args.data,
            entries_for(args.timing, before),
            steps_of(args.timing),
            args.correspondences,
            args.kp_share,
            args.device,
        )
        print("RESULT " + json.dumps(res))
        return
    if args.memory:  # child: one entry's peak RSS
        profile, name = args.memory
        entry = next(e for e in entries_for(profile, before) if e[0] == name)
        print(
            "RESULT "
            + json.dumps(
                memory(
                    profile,
                    args.data,
                    entry,
                    memory_steps(profile),
                    args.correspondences,
                    args.kp_share,
                )
            )
        )
        return
    import torch

    load = machine_load()
    profiles = {}
    for profile in args.profiles.split(","):
        t0 = time.perf_counter()
        print(
            f"[methods] {profile}: timing {len(entries_for(profile, before))} entries interleaved "
            f"...",
            flush=True,
        )
        timed = _collect(_spawn(args, "--timing", profile), f"timing {profile}")
        mem = {}
        if not args.device.startswith("cuda"):  # two at a time: a process's peak RSS is its own
            names = [name for name, _, _ in entries_for(profile, before) if "@" not in name]
            print(
                f"[methods] {profile}: peak RSS of each method alone ({', '.join(names)}) ...",
                flush=True,
            )
            for k in range(0, len(names), 2):
                procs = {name: _spawn(args, "--memory", profile, name) for name in names[k : k + 2]}
                mem.update(
                    {name: _collect(p, f"memory {profile} {name}") for name, p in procs.items()}
                )
        rows = summarise(profile, timed, mem, args.device)
        profiles[profile] = {
            "meta": {**timed["meta"], "wall_s": time.perf_counter() - t0},
            "rows": rows,
        }
        for name, r in rows.items():
            print(
                f"[methods]   {name}: {r['train_step_ms']:.0f} ms "
                f"({_interval_text(r['ratio_interval'])}"
                f"{', ' + r['verdict'] if 'verdict' in r else ''})",
                flush=True,
            )
    meta = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "device": args.device,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "data": args.data,
        "train": TRAIN_SCENE,
        "load": f"{load} (start); {machine_load()} (end)",
        "allocator": keep_freed_memory(),
        "memory": (
            "torch.cuda.max_memory_allocated per method in the timing process"
            if args.device.startswith("cuda")
            else "peak RSS (ru_maxrss) of one subprocess per method that builds it alone and "
            "trains it on the timing's first batches (cpu: 2 steps, paper: 1; two such processes "
            "at a time); extra = method - MATR; the timings interleave in another process"
        ),
    }
    body = {
        "meta": meta,
        "methods": {m: {p: profiles[p]["rows"][m] for p in profiles} for m in METHODS},
        "profiles": profiles,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "methods.json").write_text(json.dumps(body, indent=1) + "\n")
    (args.out / "methods.md").write_text(markdown(body))
    print(f"[methods] wrote {args.out / 'methods.json'} and {args.out / 'methods.md'}")


if __name__ == "__main__":
    main()
