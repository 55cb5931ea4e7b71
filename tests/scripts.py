"""Loading a benchmark or script file (``benchmarks/*.py``, ``scripts/*.py``) as a module in
tests."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent


def load_script(relative: str, name: str) -> ModuleType:
    """The file ``ROOT / relative`` executed as module ``name``, registered in ``sys.modules`` first
    (dataclasses look their module up while they are defined); a fresh module on every call, as
    each test had before."""
    spec = importlib.util.spec_from_file_location(name, ROOT / relative)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module
