"""The process's rank in a distributed run: rank 0 alone writes files and takes file locks.

Lightning re-runs the command on every rank; each rank computes the same results, and only rank 0
(the only process without distributed training) writes them. Read from Lightning's
``rank_zero_only.rank``, which it sets from the environment (``RANK``/``LOCAL_RANK``/
``SLURM_PROCID``) at import and again in every Trainer.
"""

from __future__ import annotations


def is_rank_zero() -> bool:
    """True in the process that writes (rank 0; the only one without distributed training)."""
    from lightning.pytorch.utilities.rank_zero import rank_zero_only

    return getattr(rank_zero_only, "rank", 0) == 0
