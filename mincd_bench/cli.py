"""`mincd-bench`: run, eval, rescore, figure, table, leaderboard, compare, pretrain, data
synth|prepare|check.

Each command group lives in ``mincd_bench/commands/``; this file only assembles them and turns an
InputError, a usage error or an OSError on a named path into one line on stderr with exit code 2
(no traceback); Ctrl-C exits 130.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads OpenMP; see the Makefile

import typer  # noqa: E402

from mincd_bench.errors import InputError  # noqa: E402
from mincd_bench.processes import keep_freed_memory  # noqa: E402

keep_freed_memory()

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Experiment suite and leaderboard for image-to-point-cloud registration.",
)
data_app = typer.Typer(no_args_is_help=True, help="Render, prepare and check datasets.")
app.add_typer(data_app, name="data")


def _version(value: bool) -> None:
    if value:
        from mincd_bench import __version__

        typer.echo(f"mincd-bench {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version and exit"
    ),
    verbose: bool = typer.Option(
        False, "--verbose", help="show the libraries' warnings and banners (Lightning, torch)"
    ),
) -> None:
    """Experiment suite and leaderboard for image-to-point-cloud registration."""
    if verbose:
        from mincd_bench.quiet import VERBOSE, quiet_libraries

        os.environ[VERBOSE] = "1"
        quiet_libraries()


def _register() -> None:
    """Each command module adds its commands to ``app`` or ``data_app`` (the modules import only
    typer at the top: what a command needs, torch included, loads when it runs, so ``--help`` stays
    fast)."""
    from mincd_bench.commands import (
        compare,
        convert_weights,
        figure,
        prepare,
        pretrain,
        rescore,
        run,
        synth,
        table,
    )

    for module in (compare, convert_weights, figure, prepare, pretrain, rescore, run, synth, table):
        module.register(app, data_app)


def _quiet_libraries() -> None:
    """Lightning's per-Trainer banners and tips, and a torch deprecation it triggers, drown the
    progress display of a table run; keep warnings that are about our data or config."""
    from mincd_bench.quiet import quiet_libraries

    quiet_libraries()


def _usage_errors() -> tuple[type, ...]:
    """The exception types a usage error (unknown option or command, missing or malformed value)
    arrives as: this typer vendors its own click (``typer._click``), whose ClickException derives
    from ``typer.TyperException``; an older typer raises the real click's."""
    types: list[type] = [typer.TyperException]
    try:
        import click

        types.append(click.exceptions.ClickException)
    except ImportError:
        pass
    return tuple(types)


def _usage_line(err: Exception) -> str:
    """One line: ``error: <command path>: <click's message> (see '<command path> --help')``."""
    ctx = getattr(err, "ctx", None)
    where = ctx.command_path if ctx is not None else "mincd-bench"
    message = " ".join(err.format_message().split())
    return f"error: {where}: {message} (see '{where} --help')"


def main(argv: list[str] | None = None) -> int:
    _quiet_libraries()
    _register()
    try:
        code = app(args=argv, prog_name="mincd-bench", standalone_mode=False)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        note = getattr(
            err, "note", None
        )  # a training's TrainingInterrupted: what it saved, at which step
        print(note() if note else _interrupt_line(), file=sys.stderr)
        return 130
    except SystemExit as err:
        return int(err.code or 0)
    except (
        OSError
    ) as err:  # a path the user gave (or $MINCD_RESULTS) that cannot be read or written
        if err.filename is None:
            raise
        print(
            f"error: {err.filename}: expected a path that can be read or written, found: "
            f"{err.strerror}",
            file=sys.stderr,
        )
        return 2
    except _usage_errors() as err:
        if type(err).__name__ == "NoArgsIsHelpError":  # a bare group: its help is the message
            err.show()
        else:
            print(_usage_line(err), file=sys.stderr)
        return int(getattr(err, "exit_code", 2) or 2)
    except typer.Abort as err:  # typer turns an EOFError (end of input) into Abort
        cause = err.__cause__ or err.__context__
        print(
            "error: aborted" + (f": {type(cause).__name__} {cause}".rstrip() if cause else ""),
            file=sys.stderr,
        )
        return 1
    if (
        code == 130
    ):  # typer turns Ctrl-C inside a command into Exit(130), returned without standalone mode
        print(_interrupt_line(), file=sys.stderr)
    return code if isinstance(code, int) else 0


def _interrupt_line() -> str:
    """What an interruption kept: a training's last save (or that none was made), else the records
    and files finished so far (each is written atomically when done)."""
    checkpoints = sys.modules.get("mincd_bench.bench.running.checkpoints")
    note = getattr(checkpoints, "interrupt_note", None)
    if note is None:
        return "interrupted: every record and file finished so far is kept"
    return note or "interrupted: nothing of this training was saved yet (no checkpoint)"


if __name__ == "__main__":
    sys.exit(main())
