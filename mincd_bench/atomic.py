"""Atomic file writes: a temp file in the target's folder, then ``os.replace``.

Readers never see half a file, and an interrupted run leaves either the old file or the new one.
Files get the mode a plain ``open`` would give them (0644 under the usual umask 022), not
``mkstemp``'s 0600.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _umask() -> int:
    """The process's umask (reading it means setting it; it is set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temp path beside ``path``; on a clean exit it replaces ``path``, else it is
    removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.fchmod(fd, 0o666 & ~_umask())
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes, fsync: bool = False) -> None:
    """Writes ``data`` to ``path`` atomically (``fsync``: flushed to disk before the rename); a
    failed write (disk full, a file-size limit) is an OSError that names ``path``."""
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
    except OSError as err:
        if err.filename is not None:
            raise
        raise OSError(err.errno, err.strerror, str(path)) from err


def atomic_write_text(path: str | Path, text: str) -> None:
    """UTF-8 text, fsynced (records and tables must survive a killed process)."""
    atomic_write_bytes(path, text.encode("utf-8"), fsync=True)
