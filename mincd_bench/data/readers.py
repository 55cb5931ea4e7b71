"""The raw dataset formats: format name -> reader, detection, and prepare defaults.

A format module exposes ``read_<name>(root, **kw) -> list[RawSequence]`` and
``detect(root) -> bool``; it joins ``data prepare`` / ``data check`` with one line in
:data:`FORMATS`.

Auto-detection tries formats in :data:`FORMATS` order (the most specific layouts first, the plain
RGB-D folder last) and picks the first whose ``detect`` says yes.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mincd_bench.data import rgbd_folder, rgbdv2, scannet, sevenscenes
from mincd_bench.data.frames import RawSequence, split_by_index
from mincd_bench.errors import InputError


@dataclass(frozen=True)
class Format:
    """One raw dataset format.

    Attributes:
        name: format key (``--format NAME``).
        read: ``read(root, **kw) -> list[RawSequence]``.
        detect: ``detect(root) -> bool``.
        defaults: ``data prepare`` defaults that differ for this format (e.g.
            ``{"overlap_threshold": 0.3}`` for RGB-D V2), used when the user does not set them.
    """

    name: str
    read: Callable[..., list[RawSequence]]
    detect: Callable[[Path], bool]
    defaults: dict[str, Any] = field(default_factory=dict)

    def accepts(self, keyword: str) -> bool:
        """True if ``read`` takes ``keyword`` (or ``**kw``)."""
        params = inspect.signature(self.read).parameters
        return keyword in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


# name -> format; order = auto-detection order.
FORMATS: dict[str, Format] = {
    "7scenes": Format(
        "7scenes", sevenscenes.read_7scenes, sevenscenes.detect, {"overlap_threshold": 0.5}
    ),
    "rgbdv2": Format("rgbdv2", rgbdv2.read_rgbdv2, rgbdv2.detect, {"overlap_threshold": 0.3}),
    "scannet": Format("scannet", scannet.read_scannet, scannet.detect, {"overlap_threshold": 0.5}),
    "rgbd-folder": Format(
        "rgbd-folder", rgbd_folder.read_rgbd_folder, rgbd_folder.detect, {"overlap_threshold": 0.5}
    ),
}


def get_format(name: str) -> Format:
    """The format called ``name``; unknown -> InputError listing the known ones."""
    if name not in FORMATS:
        raise InputError("--format", f"expected one of auto, {', '.join(FORMATS)}, found {name!r}")
    return FORMATS[name]


def detect_format(root: str | Path) -> Format:
    """The first format whose ``detect(root)`` is true; none -> InputError naming ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(
            root, "expected a dataset folder, found " + ("a file" if root.exists() else "nothing")
        )
    for fmt in FORMATS.values():
        if fmt.detect(root):
            return fmt
    raise InputError(
        root,
        f"expected a raw dataset folder in one of the formats {', '.join(FORMATS)} "
        f"(or a prepared one with metadata/*.pkl), recognised none",
    )


def resolve_format(root: str | Path, name: str = "auto") -> Format:
    """``name`` -> its Format; ``"auto"`` detects it from ``root``."""
    return detect_format(root) if name == "auto" else get_format(name)


def read_raw(
    root: str | Path,
    name: str = "auto",
    scenes: list[str] | None = None,
    split_by_index_fraction: float | None = None,
    **kw,
) -> tuple[Format, list[RawSequence]]:
    """Reads a raw dataset folder in format ``name`` (``auto``: detected).

    Args:
        scenes: keep only these scenes (passed to the reader when it takes ``scenes``); a name
            that is not there -> InputError listing the scenes present.
        split_by_index_fraction: see :func:`~mincd_bench.data.frames.split_by_index` (applied after
            reading, any format).
        kw: format-specific options, passed on only when the reader takes them.
    Returns:
        ``(format, sequences)``.
    """
    fmt = resolve_format(root, name)
    options = {k: v for k, v in kw.items() if v is not None and fmt.accepts(k)}
    if scenes and fmt.accepts("scenes"):
        options["scenes"] = list(scenes)
    sequences = fmt.read(Path(root), **options)
    if scenes:
        present = sorted({s.scene for s in sequences})
        missing = [s for s in scenes if s not in present]
        if missing:
            raise InputError(
                Path(root) / missing[0],
                f"expected one of the scenes present ({', '.join(present)})",
            )
        sequences = [s for s in sequences if s.scene in set(scenes)]
    if split_by_index_fraction is not None:
        sequences = split_by_index(sequences, split_by_index_fraction)
    return fmt, sequences
