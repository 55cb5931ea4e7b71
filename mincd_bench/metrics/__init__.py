"""The 2D3D-MATR evaluation protocol: per-pair metrics, per-scene then cross-scene averaging, and
the GT oracle evaluated by it."""
