"""Viewers read run records and landscapes, and never train.

- ``viewer.static``: pictures as PNG files (heatmaps with trajectories, bands, robots).
- ``viewer.server`` and ``viewer.landscape_view``: the browser viewer (viser) of 2-D runs,
  ``sigmascope view``.
"""
