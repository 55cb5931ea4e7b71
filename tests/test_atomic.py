"""atomic.py: files appear whole, with the mode a plain open gives them."""

from __future__ import annotations

import os
import stat

import pytest

from mincd_bench.atomic import atomic_write_bytes, atomic_write_text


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
