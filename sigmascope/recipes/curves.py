"""What the recipes share: learning curves against what a method spent (real episodes,
simulations), for the recipes that compare methods at equal spending (Kurenkov & Maksudov's
figures), and the ``Progress`` callback every recipe reports to."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

# progress(message, done): ``message`` says what starts now, ``done`` units of work finished
# since the last call; what a unit is each recipe's ``work_units`` says. Every recipe takes one.
Progress = Callable[[str, int], None]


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
