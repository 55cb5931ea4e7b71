"""Keeps the console for what the suite says: Lightning's per-Trainer banners and tips and the
deprecation warnings its dependencies raise are dropped, warnings about our data or config stay.

The CLI calls :func:`quiet_libraries` once; every worker process a table starts (``--jobs N``)
calls it too (``worker=True``), since a spawned process starts with the defaults again.
"""

from __future__ import annotations

import logging
import warnings

# Lightning's rank-zero info channel: "GPU available: ...", "TPU available: ...", "💡 Tip: ...",
# "`Trainer.fit` stopped: `max_epochs=N` reached."
LIGHTNING_INFO = ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero")
WARNINGS = (
    r".*isinstance\(treespec, LeafSpec\).*",
    r".*does not have many workers.*",
    r".*was configured so 100% of the batches.*",
)


def quiet_libraries(worker: bool = False) -> None:
    """Silences the messages above; ``worker``: also every deprecation warning (a worker's own
    console is shared by all workers, and the parent already showed the ones that matter)."""
    for name in LIGHTNING_INFO:
        logging.getLogger(name).setLevel(logging.WARNING)
    for message in WARNINGS:
        warnings.filterwarnings("ignore", message=message)
    if worker:
        for category in (DeprecationWarning, FutureWarning, PendingDeprecationWarning):
            warnings.filterwarnings("ignore", category=category)
