"""The growing record of the ask/tell and policy-gradient drivers: the per-iteration arrays, the
kept populations and (for an engine resumed by replay) every population's fitness, as numpy, one
iteration at a time.

A checkpoint takes the first ``done`` iterations of it (``until``): a Ctrl-C may come after an
iteration was added and before the driver counted it done, and the checkpoint must hold the run
as it was at the last completed iteration.
"""

from __future__ import annotations

import numpy as np

from sigmascope.optimizers.records import PER_ITERATION
from sigmascope.optimizers.step import Proposal, Row

KEPT = ("population", "population_fitness", "population_iterations")


class Recorder:
    def __init__(self, mean_every: int = 1, population_every: int = 0, replay: bool = False):
        self.mean_every, self.population_every = mean_every, population_every
        self.history: dict[str, list] = {name: [] for name in PER_ITERATION}
        self.kept: dict[str, list] = {name: [] for name in KEPT}
        self.told: list | None = [] if replay else None  # every population's fitness, to replay an engine

    def restore(self, history: dict[str, list], kept: dict[str, list], told: list | None) -> None:
        """Continue the record a checkpoint holds."""
        self.history, self.kept = history, kept
        if self.told is not None:
            self.told = told

    def add(self, t: int, row: Row, proposal: Proposal, wall_time: float) -> None:
        """Iteration t's row, and of its population what the record keeps (and a replay needs)."""
        self.add_row(t, row, wall_time)
        if self.told is not None:
            self.told.append(np.asarray(proposal.fitness, dtype=float))
        if self.population_every and t % self.population_every == 0:
            self.kept["population"].append(np.asarray(proposal.candidates))
            self.kept["population_fitness"].append(np.asarray(proposal.fitness))
            self.kept["population_iterations"].append(t)

    def add_row(self, t: int, row: Row, wall_time: float) -> None:
        """Iteration t's row alone: what a driver without populations (policy gradients) records."""
        history = self.history
        if t % self.mean_every == 0:
            history["mean"].append(np.asarray(row.mean))
        history["sigma"].append(np.asarray(row.sigma))
        history["fitness"].append(np.asarray(row.fitness))
        history["expected_fitness"].append(np.asarray(row.expected_fitness))
        history["nonfinite"].append(np.asarray(row.nonfinite))
        history["evaluations"].append(np.asarray(row.evaluations))
        history["wall_time"].append(wall_time)

    def until(self, done: int) -> tuple[dict[str, list], dict[str, list], list | None]:
        """(history, kept populations, told) of iterations 0 .. done - 1."""
        count = {name: done for name in PER_ITERATION}
        count["mean"] = -(-done // self.mean_every)
        history = {name: values[:count[name]] for name, values in self.history.items()}
        populations = sum(1 for i in self.kept["population_iterations"] if i < done)
        kept = {name: values[:populations] for name, values in self.kept.items()}
        return history, kept, (self.told[:done] if self.told is not None else None)

    def arrays(self, final_mean, done: int) -> dict[str, np.ndarray]:
        """The record's arrays after ``done`` iterations, ending at ``final_mean``."""
        arrays = {name: np.stack(v) if name == "mean" else np.asarray(v) for name, v in self.history.items()}
        arrays["final_mean"] = np.asarray(final_mean)
        if self.mean_every > 1:
            arrays["mean_iterations"] = np.arange(0, done, self.mean_every)
        if self.population_every:
            arrays.update({name: np.asarray(v) for name, v in self.kept.items()})
        return arrays
