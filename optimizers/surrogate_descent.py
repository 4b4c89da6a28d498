"""Gradient ascent on a surrogate gradient alone: the baseline of Maheswaranathan et al. (2019),
Figure 1 ("gradient descent on the surrogate"), and of Kurenkov & Maksudov (2021) (training on
the simulator's gradient only).

Each iteration takes one optax step along the surrogate gradient passed to ``ask``; it asks for
no candidates, so it spends no fitness evaluations (the runners still record the fitness at
the mean). A NaN, infinite or all-zero surrogate gradient skips the step. Run records give its
expected fitness as NaN: there is no population.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp

from sigmascope.optimizers.base import Optimizer, hyperparameter


@dataclasses.dataclass(frozen=True)
class SurrogateDescent(Optimizer):
    name: ClassVar[str] = "surrogate-descent"
    uses_surrogate: ClassVar[bool] = True

    learning_rate: float = hyperparameter(5e-3, "step size of the update rule")

    def population_size_for(self, dimension: int) -> int:
        return 0

    def sample(self, state, key, guide):
        """No candidates; pending: this iteration's surrogate gradient."""
        return jnp.zeros((0, state.mean.shape[0]), state.mean.dtype), guide

    def direction(self, state, candidates, fitness, finite):
        """The surrogate gradient itself (the base skips the step when it is unusable)."""
        return state.pending
