"""The CLI's exit codes and one-line errors for usage mistakes (no traceback ever)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mincd_bench.cli import main


@pytest.mark.parametrize(
    "argv, line",
    [
        (
            ["run", "--method", "matr", "--train", "office", "--bogus"],
            "error: mincd-bench run: No such option: --bogus (see 'mincd-bench run --help')",
        ),
        (["bogus"], "error: mincd-bench: No such command 'bogus'. (see 'mincd-bench --help')"),
        (
            ["data", "bogus"],
            "error: mincd-bench data: No such command 'bogus'. (see 'mincd-bench data --help')",
        ),
        (
            ["run", "--train", "office"],
            "error: mincd-bench run: Missing option '--method'. (see 'mincd-bench run --help')",
        ),
        (
            ["table"],
            "error: mincd-bench table: Missing argument 'which'. (see 'mincd-bench table --help')",
        ),
        (
            ["run", "--method", "matr", "--train", "office", "--seed", "x"],
            "error: mincd-bench run: Invalid value for '--seed': Input should be a valid integer, "
            "unable to parse string as an integer (see 'mincd-bench run --help')",
        ),
    ],
)
def test_usage_errors_are_one_line_and_exit_2(argv, line, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [line]
    assert captured.out == ""


@pytest.mark.parametrize(
    "argv, option, bound",
    [
        (
            ["run", "--method", "matr", "--train", "office", "--epochs", "-1"],
            "--epochs",
            "greater than or equal to 1",
        ),
        (
            ["run", "--method", "matr", "--train", "office", "--epochs", "0"],
            "--epochs",
            "greater than or equal to 1",
        ),
        (
            ["run", "--method", "matr", "--train", "office", "--seed", "-3"],
            "--seed",
            "greater than or equal to 0",
        ),
        (["eval", "--noise-px", "-1"], "--noise-px", "greater than or equal to 0"),
        (["eval", "--noise-px", "nan"], "--noise-px", "greater than or equal to 0"),
        (["eval", "--outliers", "2"], "--outliers", "less than or equal to 1"),
        (["table", "1", "--jobs", "0"], "--jobs", "greater than or equal to 1"),
        (["table", "1", "--seeds", "0"], "--seeds", "greater than or equal to 1"),
        (["data", "synth", "--frames", "0"], "--frames", "greater than or equal to 1"),
        (["data", "synth", "--workers", "0"], "--workers", "greater than or equal to 1"),
        (
            ["data", "check", ".", "--residual-pairs", "-1"],
            "--residual-pairs",
            "greater than or equal to 0",
        ),
    ],
)
def test_numeric_options_out_of_range_are_usage_errors(argv, option, bound, capsys):
    assert main(argv) == 2
    where = "mincd-bench " + " ".join(argv[:2] if argv[0] == "data" else argv[:1])
    assert capsys.readouterr().err.splitlines() == [
        f"error: {where}: Invalid value for '{option}': Input should be {bound} (see '{where} "
        f"--help')"
    ]


def test_a_bare_group_prints_its_help_and_exits_2(capsys):
    assert main(["data"]) == 2
    assert "Usage: mincd-bench data [OPTIONS] COMMAND [ARGS]..." in capsys.readouterr().out


def test_ctrl_c_inside_a_command_exits_130_with_the_message(monkeypatch, capsys, tmp_path):
    from mincd_bench.bench import runner

    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_tables", interrupted)
    assert main(["table", "1", "--profile", "smoke"]) == 130
    assert capsys.readouterr().err.splitlines() == [
        "interrupted: every record and file finished so far is kept"
    ]


@pytest.mark.parametrize(
    "content, found",
    [
        (b"", "found an empty file"),
        (b"\x80\x02garbage, not a checkpoint" * 8, "found an unreadable file (UnpicklingError)"),
        (b"hello world garbage", "found an unreadable file (KeyError)"),
    ],
)
def test_eval_of_an_unreadable_checkpoint_is_one_line(content, found, tmp_path, capsys):
    bad = tmp_path / "best.ckpt"
    bad.write_bytes(content)
    assert main(["eval", "--checkpoint", str(bad), "--profile", "smoke"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: --checkpoint {bad}: expected a Lightning checkpoint (.ckpt), {found}"
    ]


@pytest.mark.parametrize(
    "cfg, found", [("x", "a config of type str"), ({"model": {}}, "a config without one")]
)
def test_eval_of_a_checkpoint_whose_config_is_not_a_config_is_one_line(
    cfg, found, tmp_path, capsys
):
    import torch

    bad = tmp_path / "best.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"cfg": cfg}}, bad)
    assert main(["eval", "--checkpoint", str(bad), "--profile", "smoke"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: --checkpoint {bad}: expected a mincd-bench checkpoint (.ckpt) whose config is a "
        f"mapping with an eval section, found {found}"
    ]


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--method", "oracle", "--train", "office", "--profile", "smoke"],
        ["eval", "--profile", "smoke"],
        ["table", "1", "--profile", "smoke"],
        ["leaderboard"],
    ],
)
def test_a_results_folder_that_cannot_be_written_is_one_line(argv, tmp_path, monkeypatch, capsys):
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "file" / "results"))
    assert main(argv) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: results folder {tmp_path}/file/results: expected a writable folder "
        f"($MINCD_RESULTS moves it), found: Not a directory"
    ]


def test_sigint_during_a_table_exits_130_and_keeps_the_records(tiny_prepared, tmp_path):
    """A real Ctrl-C (SIGINT) while the second run of a smoke table trains: exit 130, the CLI's
    message, the first run's record intact (and reused by the next table command)."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from mincd_bench.bench.reporting.records import read_record

    env = {
        **os.environ,
        "MINCD_RESULTS": str(tmp_path / "results"),
        "OMP_NUM_THREADS": "1",
        "PYTHONUNBUFFERED": "1",
    }
    argv = [
        sys.executable,
        "-m",
        "mincd_bench.cli",
        "table",
        "1",
        "--profile",
        "smoke",
        "--data",
        str(tiny_prepared),
    ]
    root = Path(__file__).resolve().parents[1]
    # SIGINT at its default in the child: a test process started in the background (`cmd &` in a
    # script) ignores SIGINT, the child would inherit that and Python install no Ctrl-C handler
    table = subprocess.Popen(
        argv,
        cwd=root,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    done = next((line for line in iter(table.stdout.readline, "") if ": done in " in line), "")
    table.send_signal(signal.SIGINT)
    out, err = table.communicate(timeout=300)
    assert table.returncode == 130, err
    assert err.splitlines()[-1] == "interrupted: every record and file finished so far is kept"
    first = done.split(":")[0].strip()
    assert read_record(tmp_path / "results" / "runs" / first / "record.json").run_id == first
    assert "table 1:" not in out  # stopped: the table was not rendered as if complete


def test_an_output_path_under_a_file_is_one_line(tmp_path, capsys):
    from tests.data.box_room import make_dataset

    (tmp_path / "file").write_text("")
    raw = make_dataset(tmp_path / "raw", scenes=("chess",), seqs=1, frames=4)
    assert main(["data", "prepare", str(raw), "--out", str(tmp_path / "file" / "out")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: {tmp_path / 'file' / 'out'}: expected a path that can be read or written, found: "
        f"Not a directory"
    ]


def test_version_prints_the_package_version_and_exits_0(capsys):
    from mincd_bench import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"mincd-bench {__version__}\n"


def test_the_paper_profile_on_a_cpu_asks_for_yes_before_any_work(tmp_path, monkeypatch, capsys):
    import json

    from mincd_bench.commands import run as run_module

    monkeypatch.setenv("MINCD_RESULTS", str(tmp_path / "results"))
    monkeypatch.setattr(
        run_module.Path, "exists", lambda self: False
    )  # no GPU driver on this machine
    argv = ["run", "--method", "matr", "--train", "office", "--profile", "paper"]
    assert main(argv) == 2
    from mincd_bench.config import ROOT

    step = json.loads((ROOT / run_module.PAPER_STEP_RECORD).read_text())
    seconds = step["methods"]["matr"]["paper"]["train_step_ms"] / 1000
    assert capsys.readouterr().err.strip() == (
        "error: --profile paper: expected a GPU or --yes: there is none here, and one MATR step "
        f"takes about {seconds:.0f} s on a 2-core CPU (results/bench/methods.json), so its 20 "
        "epochs take days; add --yes to start it anyway, or use --profile cpu"
    )
    assert not (tmp_path / "results").exists()  # refused before anything was written
    run_module.refuse_paper_on_cpu("gpu")  # an explicit GPU accelerator: no question


def test_no_help_text_names_a_source_file(capfd):
    """The help of every command speaks of commands and settings, not of the package's files."""
    import re

    import typer

    from mincd_bench.cli import _register, app

    _register()  # main() registers the commands when it runs
    root = typer.main.get_command(app)
    paths = [[name] for name in root.commands if name != "data"]
    paths += [["data", name] for name in root.commands["data"].commands]
    assert [main([*path, "--help"]) for path in paths] == [0] * len(paths)
    text = capfd.readouterr().out
    assert text.count("Usage: mincd-bench") == len(paths) and len(paths) > 10
    assert re.findall(r"[\w/]+\.py\b", text) == []


@pytest.mark.parametrize(
    "argv, where",
    [
        (["run", "--method", "nope", "--train", "chess"], "--method nope"),
        (["eval", "--method", "nope"], "--method nope"),
        (["compare", "--train", "office", "--methods", "diffpnp,nope"], "--methods nope"),
        (["commit-stage2", "--method", "nope", "--train", "office"], "--method nope"),
    ],
)
def test_a_method_typo_is_refused_before_torch_loads_and_leaves_no_file(argv, where, tmp_path):
    code = (
        "import sys\n"
        "from mincd_bench.cli import main\n"
        f"code = main({argv!r})\n"
        "print(code, 'torch' in sys.modules)\n"
    )
    results = tmp_path / "results"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, "MINCD_RESULTS": str(results)},
    )
    assert (out.stdout, out.stderr) == (
        "2 False\n",
        f"error: {where}: expected one of oracle, matr, diffpnp, bpnp, mincd, matr_sn\n",
    )
    assert not results.exists()
