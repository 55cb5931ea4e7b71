"""The bench, in two rooms: running a training and a test, and reporting on what ran.

- :mod:`~mincd_bench.bench.running`: one run executed and written (``execute``), trained and tested
  through Lightning (``harness``, placed by ``trainer_settings``; checkpoints, locks, committed
  stage-2 weights), tables' runs launched (``launchers``, ``placement``, ``progress``) and the
  trunk pretrained (``pretrain``).
- :mod:`~mincd_bench.bench.reporting`: runs named and recorded (``records``), the paper tables'
  specs and plans (``specs``, ``plan``), rendered (``tables``, ``plots``, ``baselines``), the
  leaderboard, the paired comparison (``compare``, ``paired``), rescoring and figures.

``runner`` joins the two for ``mincd-bench table``: plan, execute what is missing, render.
"""
