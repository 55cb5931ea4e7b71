"""The bench: runs, their records, the paper tables and the leaderboard.

One run: ``records.py`` (:class:`RunSpec` names it, its config resolved once; :class:`RunRecord`)
-> ``execute.py`` (``run_and_write``, the one execute-and-write path of ``mincd-bench run``,
``eval`` and every table run; ``execute``) -> ``harness.py`` (training and testing through
Lightning, placed by ``trainer_settings.py``), under the locks of ``lock.py``.
A table: ``plan.py`` (the runs its cells need) -> ``runner.py`` (plan, execute, render) ->
``launchers.py`` (local, slurm, submitit-local) -> ``tables.py`` (rendering).
"""
