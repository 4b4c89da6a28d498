"""Thinning long arrays to what a screen or a figure can show: which indices to keep.

Below every layer (it imports numpy only), so the robustness report, the expected-fitness
estimate and the static viewer all keep the same points of a curve.
"""

from __future__ import annotations

import numpy as np


def evenly_spaced(count: int, points: int, *, distinct: bool = True) -> np.ndarray:
    """Indices into ``count`` items, evenly spread from the first to the last (both kept).

    With ``distinct`` (the default): at most ``points`` indices, ascending, no repeats; every
    index when ``count <= points``, none when ``count`` is 0. Without it: exactly ``points``
    rounded positions, repeating indices when there are fewer items than points (a picture of
    ``points`` instants keeps its number of instants).
    """
    if not distinct:
        return np.linspace(0, count - 1, points).round().astype(int)
    # min(): more points than items would ask linspace for a fractional step; rounding those
    # would give every index anyway, and for count 0 it would give index -1.
    return np.unique(np.linspace(0, count - 1, min(points, count)).round().astype(int))


def decimate(values, points: int) -> np.ndarray:
    """At most ``points`` rows of ``values``, evenly spread, first and last kept."""
    values = np.asarray(values)
    if len(values) <= points:
        return values
    return values[evenly_spaced(len(values), points)]


def strided(values, most: int) -> np.ndarray:
    """Every k-th row and the last, k the smallest step that leaves about ``most`` rows.

    Unlike ``decimate`` the step is a whole number (a line keeps its sampling rhythm), and the
    last row is appended even when the stride already ends on it (a repeated vertex draws
    nothing on a line, and callers have relied on this exact count).
    """
    values = np.asarray(values)
    step = max(1, -(-len(values) // most))
    return values if step == 1 else np.concatenate([values[::step], values[-1:]])
