"""Reporting: a run named and recorded (``records``: :class:`RunSpec`, :class:`RunRecord`), the
paper tables' specs and the runs their cells need (``specs``, ``plan``), rendered beside the paper's
numbers (``tables``, ``plots``, ``baselines``), the leaderboard, the paired comparison of the
methods (``compare``, ``paired``), rescoring from saved correspondences, figures, measurements of
records and time estimates."""
