"""Methods: the MATR LightningModule and its variants, plus the GT `oracle`.

:data:`PAPER_NAMES` lists every method key (with the paper's name for it); :func:`method_class`
imports the classes (torch and Lightning load with them, so a light import of this package,
e.g. a table's specs checking their method keys, stays light).
"""

from __future__ import annotations

PAPER_NAMES = {
    "oracle": "Oracle (GT corr.)",
    "matr": "MATR",
    "diffpnp": "+Diff. PnP",
    "bpnp": "+BPnPNet",
    "mincd": "+MinCD-Net",
    "matr_sn": "MATR+SN",
}


def check_method(key: str, where: str = "--method") -> str:
    """``key`` when it names a method; InputError otherwise (nothing heavy imported: a typo is
    refused before torch loads)."""
    if key not in PAPER_NAMES:
        from mincd_bench.errors import InputError

        raise InputError(f"{where} {key}", f"expected one of {', '.join(PAPER_NAMES)}")
    return key


def method_class(key: str):
    """The class of method ``key`` (the oracle's is no LightningModule); InputError for an unknown
    key."""
    check_method(key)
    from mincd_bench.methods.base import MatrMethod
    from mincd_bench.methods.bpnp import BPnPMethod
    from mincd_bench.methods.diffpnp import DiffPnPMethod
    from mincd_bench.methods.matr_sn import MatrSNMethod
    from mincd_bench.methods.mincd import MinCDMethod
    from mincd_bench.metrics.oracle import Oracle

    classes = {
        "oracle": Oracle,
        "matr": MatrMethod,
        "diffpnp": DiffPnPMethod,
        "bpnp": BPnPMethod,
        "mincd": MinCDMethod,
        "matr_sn": MatrSNMethod,
    }
    return classes[key]
