"""The suite's console log: ``logging`` under the ``mincd_bench`` logger, info to stdout and
warnings up to stderr, each record one plain line.

Library code reports through :func:`info` and :func:`warning` (or ``logging.getLogger(__name__)``
below ``mincd_bench``) instead of ``print``; the CLI's own results (tables, records) stay on the
console. The handlers look ``sys.stdout`` / ``sys.stderr`` up at each record, so a redirected or
captured stream gets the line, and they neither wrap nor pad: a log written to a file reads as the
console did. ``MINCD_LOG_LEVEL`` (``DEBUG``, ``INFO``, ``WARNING``...) sets the level; default INFO.
"""

from __future__ import annotations

import logging
import os
import sys

NAME = "mincd_bench"


class _Stream(logging.StreamHandler):
    """A handler on the current ``sys.stdout`` (``stderr``: the current ``sys.stderr``)."""

    def __init__(self, stderr: bool):
        super().__init__()
        self._stderr = stderr

    @property
    def stream(self):
        return sys.stderr if self._stderr else sys.stdout

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ sets it; the property decides
        pass


def logger() -> logging.Logger:
    """The ``mincd_bench`` logger, its two handlers installed once."""
    log = logging.getLogger(NAME)
    if not getattr(log, "_mincd_handlers", False):
        out, err = _Stream(stderr=False), _Stream(stderr=True)
        out.addFilter(lambda record: record.levelno < logging.WARNING)
        err.setLevel(logging.WARNING)
        for handler in (out, err):
            handler.setFormatter(logging.Formatter("%(message)s"))
            log.addHandler(handler)
        log.setLevel(os.environ.get("MINCD_LOG_LEVEL", "INFO").upper())
        log.propagate = False
        log._mincd_handlers = True
    return log


def info(line: str) -> None:
    logger().info(line)


def warning(line: str) -> None:
    logger().warning(line)
