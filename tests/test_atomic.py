"""atomic.py: files appear whole, with the mode a plain open gives them."""

from __future__ import annotations

import os
import stat

import pytest

from mincd_bench.atomic import atomic_write_bytes, atomic_write_text
from tests.limits import under_file_size_limit


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_keep_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "record.json", "{}")
        atomic_write_bytes(tmp_path / "a" / "b.bin", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "record.json").stat().st_mode) == mode
    assert stat.S_IMODE((tmp_path / "a" / "b.bin").stat().st_mode) == mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "record.json"]  # no temp file left


def test_a_failed_write_names_the_target_and_leaves_no_temp_file(tmp_path):
    """A real short write (``ulimit -f``) raises an OSError naming the file the caller asked for
    (the CLI's one-line error needs a filename), and nothing is left beside it."""
    target = tmp_path / "big.npy"
    code = (
        "import sys\n"
        "from mincd_bench.atomic import atomic_write_bytes\n"
        "try:\n"
        "    atomic_write_bytes(sys.argv[1], bytes(1 << 20))\n"
        "except OSError as err:\n"
        "    print(err.errno, err.strerror, err.filename)\n"
    )
    out = under_file_size_limit(1 << 16, code, str(target))
    assert (out.returncode, out.stderr, out.stdout) == (0, "", f"27 File too large {target}\n")
    assert list(tmp_path.iterdir()) == []
