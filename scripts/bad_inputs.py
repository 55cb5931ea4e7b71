"""Feeds the CLI bad inputs, each in its own process, and tables what came back ->
docs/bad-inputs.md.

Every case must end with exit code 2 (130 for an interrupt), print one
``error: <where>: <expected>`` line on stderr and no traceback, and leave nothing half-written. The
cases run against a scratch results folder and a scratch data folder (``MINCD_RESULTS``,
``MINCD_DATA``), so a case that is not rejected before it starts work shows up as a timeout instead
of rendering the default data. A tiny prepared set (one synthetic scene, rendered first, ~1 min)
serves the cases that need real data next to a bad option.

Usage: python scripts/bad_inputs.py [--out docs/bad-inputs.md] [--only SUBSTRING] [--timeout 90]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-c", "import sys; from mincd_bench.cli import main; sys.exit(main())"]


@dataclass
class Case:
    what: str
    argv: list[str]
    expect: int = 2
    env: dict | None = None
    file_size_limit: int | None = None  # bytes (``ulimit -f``) for the case's process


def cases(w: Path, data: Path) -> list[Case]:
    """The bad inputs; ``w`` is a scratch folder with the files they need, ``data`` a prepared
    set."""
    d, ckpt0, ckptx, txt = (
        str(data),
        str(w / "empty.ckpt"),
        str(w / "junk.ckpt"),
        str(w / "notes.txt"),
    )

    def smoke(method: str = "matr", data: str = d) -> list[str]:
        return ["run", "--method", method, "--train", "chess", "--data", data, "--profile", "smoke"]

    run = smoke()
    under_file = {"MINCD_RESULTS": str(w / "notes.txt" / "results")}
    bad_records = {"MINCD_RESULTS": str(w / "bad-results")}
    return [
        # usage errors
        Case("unknown command", ["frobnicate"]),
        Case("unknown option", run + ["--bogus"]),
        Case("missing required option", ["run", "--method", "matr"]),
        Case("option without its value", ["run", "--method", "matr", "--train"]),
        Case("unknown data subcommand", ["data", "frobnicate"]),
        Case("unknown method", ["run", "--method", "nope", "--train", "chess", "--data", d]),
        Case(
            "oracle has no training to run",
            smoke("oracle") + ["--epochs", "0"],
        ),
        Case(
            "unknown train scene",
            ["run", "--method", "matr", "--train", "atlantis", "--data", d, "--profile", "smoke"],
        ),
        Case("unknown test scene", run + ["--test", "atlantis"]),
        Case("empty scene list", ["run", "--method", "matr", "--train", ",", "--data", d]),
        Case(
            "unknown profile",
            ["run", "--method", "matr", "--train", "chess", "--data", d, "--profile", "laptop"],
        ),
        Case("profile YAML that does not exist", run[:-1] + [str(w / "nope.yaml")]),
        Case("profile YAML that is not YAML", run[:-1] + [txt]),
        Case(
            "data path that does not exist",
            ["run", "--method", "matr", "--train", "chess", "--data", str(w / "nope")],
        ),
        Case(
            "data path that is a file",
            ["run", "--method", "matr", "--train", "chess", "--data", txt],
        ),
        Case(
            "data folder that is not prepared",
            ["run", "--method", "matr", "--train", "chess", "--data", str(w)],
        ),
        Case(
            "unknown stand-in name",
            ["run", "--method", "matr", "--train", "chess", "--data", "synthetic-mars"],
        ),
        # numbers
        Case("--epochs -1", run + ["--epochs", "-1"]),
        Case("--epochs 0", run + ["--epochs", "0"]),
        Case("--epochs abc", run + ["--epochs", "abc"]),
        Case("--seed -3", run + ["--seed", "-3"]),
        Case("--num-nodes 0", run + ["--num-nodes", "0"]),
        Case("--devices -2", run + ["--devices", "-2"]),
        Case("--precision 8", run + ["--precision", "8"]),
        Case("--strategy bogus", run + ["--strategy", "bogus"]),
        Case("--accelerator tpu-ish", run + ["--accelerator", "quantum"]),
        Case("--logger bogus", run + ["--logger", "bogus"]),
        # overrides
        Case("--set unknown key", run + ["--set", "eval.nope=1"]),
        Case("--set without =", run + ["--set", "eval.ransac_iterations"]),
        Case("--set int key given a string", run + ["--set", "eval.ransac_iterations=abc"]),
        Case("--set float key given a string", run + ["--set", "eval.ir_threshold=far"]),
        Case("--set float key given a list", run + ["--set", "data.augment.rotation=[1,2]"]),
        Case("--set list key given a scalar", run + ["--set", "data.image_size=64"]),
        Case("--set a section as a value", run + ["--set", "eval=3"]),
        Case("--set negative RANSAC iterations", run + ["--set", "eval.ransac_iterations=-5"]),
        Case(
            "--set train.init to a missing trunk",
            run + ["--set", "train.init=" + str(w / "no-trunk.pt")],
        ),
        Case("--set train.init to a foreign file", run + ["--set", "train.init=" + txt]),
        Case(
            "--set unknown mincd detector",
            smoke("mincd") + ["--set", "mincd.detector=orb"],
        ),
        # checkpoints
        Case(
            "eval --checkpoint that does not exist",
            ["eval", "--checkpoint", str(w / "nope.ckpt"), "--data", d],
        ),
        Case("eval --checkpoint of 0 bytes", ["eval", "--checkpoint", ckpt0, "--data", d]),
        Case("eval --checkpoint of random bytes", ["eval", "--checkpoint", ckptx, "--data", d]),
        Case("eval --checkpoint that is a folder", ["eval", "--checkpoint", str(w), "--data", d]),
        Case(
            "eval --outliers 1.5", ["eval", "--data", d, "--profile", "smoke", "--outliers", "1.5"]
        ),
        Case("eval --noise-px -1", ["eval", "--data", d, "--profile", "smoke", "--noise-px", "-1"]),
        Case(
            "eval a learned method without a checkpoint", ["eval", "--method", "matr", "--data", d]
        ),
        # results folder
        Case("results folder under a file: run", run, env=under_file),
        Case(
            "results folder under a file: eval",
            ["eval", "--data", d, "--profile", "smoke"],
            env=under_file,
        ),
        Case(
            "results folder under a file: table",
            ["table", "1", "--data", d, "--profile", "smoke"],
            env=under_file,
        ),
        Case("results folder under a file: leaderboard", ["leaderboard"], env=under_file),
        # tables
        Case("table 9", ["table", "9"]),
        Case("table abc", ["table", "abc"]),
        Case("table --seeds 0", ["table", "1", "--seeds", "0"]),
        Case("table --jobs 0", ["table", "1", "--jobs", "0"]),
        Case("table --launcher bogus", ["table", "1", "--launcher", "bogus", "--dry-run"]),
        Case("table --data that does not exist", ["table", "1", "--data", str(w / "nope")]),
        Case(
            "table --data-rgbdv2 that is a file", ["table", "3", "--data-rgbdv2", txt, "--dry-run"]
        ),
        Case(
            "table --gpus-per-job 0",
            ["table", "1", "--gpus-per-job", "0", "--launcher", "slurm", "--dry-run"],
        ),
        # data commands
        Case(
            "data synth unknown dataset",
            ["data", "synth", "--dataset", "mars", "--out", str(w / "s1")],
        ),
        Case(
            "data synth unknown scene",
            ["data", "synth", "--scenes", "atlantis", "--out", str(w / "s2")],
        ),
        Case("data synth --frames 0", ["data", "synth", "--frames", "0", "--out", str(w / "s3")]),
        Case("data synth --workers 0", ["data", "synth", "--workers", "0", "--out", str(w / "s4")]),
        Case(
            "data synth --out under a file",
            [
                "data",
                "synth",
                "--scenes",
                "chess",
                "--frames",
                "2",
                "--out",
                str(w / "notes.txt" / "x"),
            ],
        ),
        Case(
            "data prepare missing source",
            ["data", "prepare", str(w / "nope"), "--out", str(w / "p1")],
        ),
        Case(
            "data prepare source of unknown layout",
            ["data", "prepare", str(w / "empty-dir"), "--out", str(w / "p2")],
        ),
        Case(
            "data prepare --voxel -1",
            ["data", "prepare", d, "--out", str(w / "p3"), "--voxel", "-1"],
        ),
        Case(
            "data prepare --split-by-index 2",
            ["data", "prepare", d, "--out", str(w / "p4"), "--split-by-index", "2"],
        ),
        Case(
            "data prepare --fragment-frames 0",
            ["data", "prepare", d, "--out", str(w / "p5"), "--fragment-frames", "0"],
        ),
        Case(
            "data prepare --overlap-threshold 3",
            ["data", "prepare", d, "--out", str(w / "p6"), "--overlap-threshold", "3"],
        ),
        Case(
            "data prepare --image-offset sideways",
            ["data", "prepare", d, "--out", str(w / "p7"), "--image-offset", "sideways"],
        ),
        Case(
            "data prepare --format bogus",
            ["data", "prepare", d, "--out", str(w / "p8"), "--format", "bogus"],
        ),
        Case(
            "data prepare --reader-option without =",
            ["data", "prepare", d, "--out", str(w / "p9"), "--reader-option", "split"],
        ),
        Case("data check missing folder", ["data", "check", str(w / "nope")]),
        Case("data check empty folder", ["data", "check", str(w / "empty-dir")]),
        Case("data default unknown name", ["data", "default", "mars"]),
        # the others
        Case("pretrain --hours -1", ["pretrain", "--hours", "-1"]),
        Case("pretrain --steps 0", ["pretrain", "--steps", "0"]),
        Case(
            "pretrain --data that does not exist",
            ["pretrain", "--data", str(w / "nope"), "--steps", "1"],
        ),
        Case(
            "convert-weights of random bytes", ["convert-weights", ckptx, "--out", str(w / "t.pt")]
        ),
        Case(
            "convert-weights missing file",
            ["convert-weights", str(w / "nope.pth.tar"), "--out", str(w / "t.pt")],
        ),
        Case("rescore unknown run", ["rescore", "no-such-run"]),
        Case(
            "rescore --ransac-iterations 0", ["rescore", "no-such-run", "--ransac-iterations", "0"]
        ),
        Case("figure without runs", ["figure"]),
        Case("figure unknown run", ["figure", "no-such-run"]),
        # values that pass a type check but would give a silently wrong result
        Case("--set train.lr=.inf", run + ["--set", "train.lr=.inf"]),
        Case(
            "--set eval.ransac_iterations beyond OpenCV's int",
            run + ["--set", "eval.ransac_iterations=99999999999"],
        ),
        Case(
            "rescore --ransac-iterations beyond OpenCV's int",
            ["rescore", "no-such-run", "--ransac-iterations", "99999999999"],
        ),
        Case("--seed beyond 32 bits", run + ["--seed", "99999999999"]),
        Case("--set eval.rr_thresholds=[]", run + ["--set", "eval.rr_thresholds=[]"]),
        Case("profile YAML with an unknown key", run[:-1] + [str(w / "typo.yaml")]),
        Case(
            "profile YAML with a section that is not a mapping", run[:-1] + [str(w / "flat.yaml")]
        ),
        Case("leaderboard over a record that is not UTF-8", ["leaderboard"], env=bad_records),
        *[
            Case(
                f"leaderboard over a record {what}",
                ["leaderboard"],
                env={"MINCD_RESULTS": str(w / root)},
            )
            for what, root in (
                ("that is a JSON string", "bad-results-str"),
                ("whose spec is a number", "bad-results-spec"),
                ("whose IR is a word", "bad-results-ir"),
            )
        ],
        Case(
            "rescore --seed beyond 64 bits",
            ["rescore", "no-such-run", "--seed", "99999999999999999999"],
        ),
        *[
            Case(f"eval --checkpoint {what}", ["eval", "--checkpoint", str(w / name), "--data", d])
            for what, name in (
                ("of a file without a state_dict", "no-state.ckpt"),
                ("of a list", "list.ckpt"),
                ("whose config is a string", "cfg-string.ckpt"),
                ("whose config lacks an eval section", "cfg-no-eval.ckpt"),
                ("of a trunk without neighbor_limits", "no-limits.pt"),
            )
        ],
        Case("data check of a half-prepared folder", ["data", "check", str(w / "tiny-half")]),
        Case(
            "run on a half-prepared folder",
            smoke("matr", str(w / "tiny-half")),
        ),
        Case(
            "a trunk whose bytes do not match its record",
            smoke() + ["--set", f"train.init={w / 'bad-trunk.pt'}"],
        ),
        # the paper's inputs and normal maps
        Case(
            "paper inputs on a prepared set of format 2",
            smoke("mincd", str(w / "tiny-format2")),
        ),
        Case(
            "data check: a normal map of the wrong size", ["data", "check", str(w / "tiny-normals")]
        ),
        # faults of files a finished smoke training left (setup trains one)
        Case("eval --checkpoint with NaN weights", ["eval", "--checkpoint", str(w / "nan.ckpt")]),
        Case(
            "rescore over a truncated correspondences.npz",
            ["rescore", (w / "run-id.txt").read_text()],
            env={"MINCD_RESULTS": str(w / "res-npz")},
        ),
        Case("run over a corrupt trained.json", run, env={"MINCD_RESULTS": str(w / "res-trained")}),
        *[
            Case(
                f"pretrain over {what}",
                ["pretrain", "--profile", "smoke", "--data", d, "--steps", "1", "--out", str(out)],
            )
            for what, out in (
                ("a truncated last.ckpt", w / "pt-truncated"),
                ("a corrupt trunk record", w / "pt-record"),
            )
        ],
        Case(
            "data prepare past the file-size limit (ulimit -f 100 kB)",
            [
                "data",
                "prepare",
                str(w / "tiny"),
                "--out",
                str(w / "p-fsize"),
                "--fragment-frames",
                "5",
            ],
            file_size_limit=100_000,
        ),
        Case(
            "a checkpoint save past the file-size limit (ulimit -f 1 MB)",
            run,
            env={"MINCD_RESULTS": str(w / "res-fsize")},
            file_size_limit=1 << 20,
        ),
    ]


def setup(w: Path) -> Path:
    """Scratch files the cases need, and a tiny prepared set (returned)."""
    (w / "empty.ckpt").write_bytes(b"")
    (w / "junk.ckpt").write_bytes(os.urandom(4096))
    (w / "notes.txt").write_text("not yaml: [\n")
    (w / "empty-dir").mkdir()
    raw, prepared = w / "tiny", w / "tiny-prepared"
    env = {**os.environ, "MINCD_RESULTS": str(w / "results"), "MINCD_DATA": str(w / "data")}
    for argv in (
        ["data", "synth", "--scenes", "chess", "--frames", "30", "--out", str(raw), "--quiet"],
        ["data", "prepare", str(raw), "--out", str(prepared), "--fragment-frames", "5"],
    ):
        subprocess.run(CLI + argv, env=env, check=True, capture_output=True, cwd=ROOT)
    _bad_extras(w, raw, prepared)
    _trained_extras(w, prepared, env)
    return prepared


def _trained_extras(w: Path, prepared: Path, env: dict) -> None:
    """A smoke training on the tiny set, and damaged copies of what it left: its checkpoint with
    NaN weights, results roots with a truncated correspondences.npz and a corrupt trained.json,
    pretrain folders with a truncated last.ckpt and a corrupt trunk record."""
    import torch

    results = w / "results-trained"
    argv = ["run", "--method", "matr", "--train", "chess", "--data", str(prepared)]
    subprocess.run(
        CLI + argv + ["--profile", "smoke"],
        env={**env, "MINCD_RESULTS": str(results)},
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    (run_dir,) = (results / "runs").glob("matr-*")
    (w / "run-id.txt").write_text(run_dir.name)
    (last,) = (results / "trainings").glob("*/checkpoints/last.ckpt")
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    next(iter(ckpt["state_dict"].values())).fill_(float("nan"))
    torch.save(ckpt, w / "nan.ckpt")
    shutil.copytree(results, w / "res-npz")
    npz = w / "res-npz" / "runs" / run_dir.name / "correspondences.npz"
    npz.write_bytes(npz.read_bytes()[:500])
    shutil.copytree(results, w / "res-trained")
    shutil.rmtree(w / "res-trained" / "runs")  # the run is tested again, from its training
    next((w / "res-trained" / "trainings").glob("*/trained.json")).write_text("{")
    (w / "pt-truncated").mkdir()
    (w / "pt-truncated" / "last.ckpt").write_bytes(last.read_bytes()[:1000])
    (w / "pt-record").mkdir()
    shutil.copy(ROOT / "results" / "trunk" / "matr-cpu.pt", w / "pt-record" / "matr-smoke.pt")
    (w / "pt-record" / "matr-smoke.json").write_text("{")


def _record_body() -> dict:
    """A run record's fields, as a schema-2 record holds them (values that parse)."""
    return {
        "spec": {
            "method": "matr",
            "train": ["chess"],
            "test": [],
            "data": "synthetic",
            "profile": "smoke",
            "seed": 0,
            "overrides": [],
            "test_data": "",
            "checkpoint": "",
        },
        "metrics": {"chess": {"IR": 0.5}},
        "mean": {"IR": 0.5},
        "config": {},
        "data": {"name": "synthetic"},
        "schema": 2,
    }


def _bad_extras(w: Path, raw: Path, prepared: Path) -> None:
    """The scratch inputs of the later cases: profile YAMLs with a typo'd key and a flat section, a
    results folder holding a record that is not UTF-8, the tiny set's metadata set back to format 2,
    and a copy of its raw frames with one normal map of the wrong size."""
    import json
    import pickle

    import numpy as np

    from mincd_bench.data.normals import normal_map_path, write_normal_map

    (w / "typo.yaml").write_text("train:\n  epochz: 3\n")
    (w / "flat.yaml").write_text("eval: 5\n")
    for root, body in (
        ("bad-results", b"\xff\xfe{"),
        ("bad-results-str", b'"ab"'),
        ("bad-results-spec", b'{"spec": 5}'),
        ("bad-results-ir", json.dumps({**_record_body(), "mean": {"IR": "high"}}).encode()),
    ):
        record = w / root / "runs" / "x" / "record.json"
        record.parent.mkdir(parents=True)
        record.write_bytes(body)
    import torch

    torch.save({"neighbor_limits": [8]}, w / "no-state.ckpt")
    torch.save([1, 2], w / "list.ckpt")
    torch.save({"state_dict": {}, "hyper_parameters": {"cfg": "x"}}, w / "cfg-string.ckpt")
    torch.save(
        {"state_dict": {}, "hyper_parameters": {"cfg": {"train": {}}}}, w / "cfg-no-eval.ckpt"
    )
    torch.save({"format": "mincd-bench-trunk/1", "state_dict": {}}, w / "no-limits.pt")
    half = w / "tiny-half"
    shutil.copytree(prepared, half)
    summary = json.loads((half / "summary.json").read_text())
    (half / "summary.json").write_text(json.dumps({**summary, "complete": False}))
    trunk = ROOT / "results" / "trunk" / "matr-cpu.pt"
    shutil.copy(trunk, w / "bad-trunk.pt")
    shutil.copy(trunk.with_suffix(".json"), w / "bad-trunk.json")
    with open(w / "bad-trunk.pt", "ab") as f:
        f.write(b"x")
    old = w / "tiny-format2"
    shutil.copytree(prepared, old)
    for path in (old / "metadata").glob("*.pkl"):
        entries = pickle.loads(path.read_bytes())
        path.write_bytes(pickle.dumps([{**e, "format_version": 2} for e in entries]))
    params = json.loads((old / "prepare.json").read_text())
    (old / "prepare.json").write_text(json.dumps({**params, "format_version": 2}))
    normals = w / "tiny-normals"
    shutil.copytree(raw, normals)
    color = sorted(normals.glob("chess/seq-*/frame-000000.color.png"))[0]
    write_normal_map(
        normal_map_path(color), np.zeros((10, 12, 3), np.float32) + np.float32([0, 0, -1])
    )


def run_case(case: Case, w: Path, timeout: float) -> dict:
    env = {
        **os.environ,
        "MINCD_RESULTS": str(w / "results"),
        "MINCD_DATA": str(w / "data"),
        "COLUMNS": "120",
        **(case.env or {}),
    }
    limit = case.file_size_limit

    def file_size_limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))

    t = time.perf_counter()
    try:
        proc = subprocess.run(
            CLI + case.argv,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=ROOT,
            preexec_fn=file_size_limit if limit else None,
        )
        code, err = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired as exc:
        code, err = (
            None,
            (exc.stderr or b"").decode() if isinstance(exc.stderr, bytes) else (exc.stderr or ""),
        )
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error: ")]
    traceback = any("Traceback (most recent call last)" in line for line in lines)
    clean = code == case.expect and not traceback and len(errors) == 1
    first = errors[0] if errors else (lines[0] if lines else "")
    return {
        "what": case.what,
        "argv": case.argv,
        "exit": code,
        "first": first,
        "traceback": traceback,
        "clean": bool(clean),
        "seconds": time.perf_counter() - t,
    }


def markdown(rows: list[dict], w: Path, data: Path) -> str:
    def shown(argv: list[str]) -> str:
        text = (
            " ".join(argv)
            .replace(str(data), "TINY")
            .replace(str(w), "W")
            .replace(str(ROOT), "REPO")
        )
        return text.replace("|", "\\|")

    bad = [r for r in rows if not r["clean"]]
    out = [
        "# Bad inputs against the CLI",
        "",
        "Generated by `python scripts/bad_inputs.py`; do not edit. "
        f"{len(rows)} cases, "
        f"{len(rows) - len(bad)} clean (the expected exit code, one `error:` line, no traceback), "
        f"{sum(r['traceback'] for r in rows)} tracebacks, {sum(r['exit'] is None for r in rows)} "
        f"timeouts. W = a scratch folder, TINY = a tiny prepared set, REPO = the checkout.",
        "",
        "| case | command | exit | first line on stderr | clean |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        first = (
            r["first"].replace(str(data), "TINY").replace(str(w), "W").replace(str(ROOT), "REPO")
        ).replace("|", "\\|")
        out.append(
            f"| {r['what']} | `mincd-bench {shown(r['argv'])}` | "
            f"{'timeout' if r['exit'] is None else r['exit']} | {first[:160]} | "
            f"{'yes' if r['clean'] else '**no**'} |"
        )
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bad-inputs.md")
    ap.add_argument("--only", help="run only the cases whose description contains this")
    ap.add_argument("--timeout", type=float, default=90.0)
    args = ap.parse_args()
    w = Path(tempfile.mkdtemp(prefix="mincd-bad-"))
    try:
        data = setup(w)
        todo = [c for c in cases(w, data) if not args.only or args.only in c.what]
        rows = []
        for i, case in enumerate(todo):
            rows.append(run_case(case, w, args.timeout))
            r = rows[-1]
            print(
                f"[{i + 1}/{len(todo)}] {'ok ' if r['clean'] else 'BAD'} exit {r['exit']} "
                f"{r['what']}: {r['first'][:100]}",
                flush=True,
            )
        if not args.only:
            args.out.write_text(markdown(rows, w, data))
            print(f"wrote {args.out}")
        return 0 if all(r["clean"] for r in rows) else 1
    finally:
        shutil.rmtree(w, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
