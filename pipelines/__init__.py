"""Data preparation steps: calibration, detection, tracking, triangulation, normalization,
viseme grouping, export.  Each step is a module runnable alone; no Qt."""
