"""The suite's console log (mincd_bench/log.py): plain lines, info on stdout, warnings on stderr,
whichever stream is current; and no print() in library code."""

from __future__ import annotations

import ast
import logging
from pathlib import Path

from mincd_bench import log

PACKAGE = Path(__file__).resolve().parent.parent / "mincd_bench"


def test_info_goes_to_stdout_and_warnings_to_stderr_as_plain_unwrapped_lines(capsys):
    long = "x" * 150 + " [bold]not markup[/]"
    log.info(long)
    log.warning("waiting: a lock")
    captured = capsys.readouterr()
    assert captured.out == long + "\n" and captured.err == "waiting: a lock\n"


def test_the_level_filters_info(capsys):
    logger = log.logger()
    before = logger.level
    try:
        logger.setLevel(logging.WARNING)
        log.info("hidden")
        log.warning("shown")
    finally:
        logger.setLevel(before)
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "shown\n"
    ours = [h for h in log.logger().handlers if isinstance(h, log._Stream)]  # pytest adds its own
    assert len(ours) == 2  # installed once, however often it is asked for


def test_library_code_has_no_print_outside_the_cli():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "cli.py":
            continue  # the CLI's own output: errors and results
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "print"
            ):
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert found == []
