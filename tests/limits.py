"""Running a snippet of code in a child process under a file-size limit (``ulimit -f``): a real
short write, as a full disk or a quota gives, without touching the test process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def under_file_size_limit(limit: int, code: str, *args: str) -> subprocess.CompletedProcess:
    """``python -c code args...`` with ``RLIMIT_FSIZE`` at ``limit`` bytes (Python ignores SIGXFSZ,
    so the write fails with EFBIG instead of killing the child); its output captured as text."""
    prologue = (
        "import resource\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({int(limit)}, resource.RLIM_INFINITY))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", prologue + code, *args], capture_output=True, text=True, cwd=ROOT
    )
