"""Methods: the MATR LightningModule and its variants, plus the GT `oracle`.

``METHODS`` maps a method key to ``module:Class``; a key is available when its module imports.
"""

from __future__ import annotations

import importlib

METHODS = {
    "oracle": "mincd_bench.metrics.oracle:Oracle",
    "matr": "mincd_bench.methods.base:MatrMethod",
    "diffpnp": "mincd_bench.methods.diffpnp:DiffPnPMethod",
    "bpnp": "mincd_bench.methods.bpnp:BPnPMethod",
    "mincd": "mincd_bench.methods.mincd:MinCDMethod",
}
PAPER_NAMES = {"oracle": "Oracle (GT corr.)", "matr": "MATR", "diffpnp": "+Diff. PnP", "bpnp": "+BPnPNet",
               "mincd": "+MinCD-Net"}


def method_class(key: str):
    from mincd_bench.errors import InputError

    if key not in METHODS:
        raise InputError(f"--method {key}", f"expected one of {', '.join(METHODS)}")
    module, name = METHODS[key].split(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise InputError(f"--method {key}", f"method not implemented yet ({err})") from err


def available_methods() -> set[str]:
    """Method keys whose implementation imports."""
    out = set()
    for key, target in METHODS.items():
        module, name = target.split(":")
        try:
            if hasattr(importlib.import_module(module), name):
                out.add(key)
        except ImportError:
            pass
    return out
