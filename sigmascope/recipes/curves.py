"""Learning curves against what a method spent (real episodes, simulations), shared by the recipes
that compare methods at equal spending (Kurenkov & Maksudov's figures)."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def on_a_grid(curves: Sequence[tuple[np.ndarray, np.ndarray]], budget: int) -> tuple[np.ndarray, np.ndarray]:
    """Each (spent (K,), value (K,)) curve as a step function of spending (the last measured
    value holds until the next; before the first, the first) at 1, 2, ..., ``budget``, one row
    per curve, so that medians over seeds are taken at equal spending."""
    grid = np.arange(1, budget + 1)
    rows = []
    for spent, value in curves:
        index = np.searchsorted(spent, grid, side="right") - 1
        rows.append(np.where(index >= 0, value[np.maximum(index, 0)], value[0]))
    return grid, np.asarray(rows)


def first_spent(spent: np.ndarray, reached: np.ndarray, budget: int) -> int:
    """What had been spent when ``reached`` (bool per point) first held; the budget if never."""
    hits = np.nonzero(reached)[0]
    return int(spent[hits[0]]) if hits.size else int(budget)
