"""Keeps the console for what the suite says: Lightning's per-Trainer banners, tips and warnings
and the deprecation warnings its dependencies raise are dropped, warnings about our data or config
stay. ``--verbose`` (:data:`VERBOSE` in the environment, so a table's workers see it too) shows
them all.

The CLI calls :func:`quiet_libraries` once; every worker process a table starts (``--jobs N``)
calls it too (``worker=True``), since a spawned process starts with the defaults again.
"""

from __future__ import annotations

import logging
import os
import warnings

VERBOSE = "MINCD_VERBOSE"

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
    if os.environ.get(VERBOSE):
        warnings.simplefilter("default")
        for name in LIGHTNING_INFO:
            logging.getLogger(name).setLevel(logging.NOTSET)  # Lightning's own level again
        return
    # Lightning's own warnings (a loader of zero length when a split has no validation pairs, a
    # checkpoint monitor not yet logged, ...) speak of its internals, not of the user's input
    warnings.filterwarnings("ignore", module=r"lightning(\.|$)")
    for name in LIGHTNING_INFO:
        logging.getLogger(name).setLevel(logging.WARNING)
    for message in WARNINGS:
        warnings.filterwarnings("ignore", message=message)
    if worker:
        for category in (DeprecationWarning, FutureWarning, PendingDeprecationWarning):
            warnings.filterwarnings("ignore", category=category)
