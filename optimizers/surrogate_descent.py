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

from sigmascope.optimizers import updates
from sigmascope.optimizers.base import Info, Optimizer, State, hyperparameter, where_tree


@dataclasses.dataclass(frozen=True)
class SurrogateDescent(Optimizer):
    name: ClassVar[str] = "surrogate-descent"
    uses_surrogate: ClassVar[bool] = True

    learning_rate: float = hyperparameter(5e-3, "step size of the update rule")

    def population_size_for(self, dimension: int) -> int:
        return 0

    def _initial_pending(self, theta, dimension):
        return ()

    def _initial_memory(self, theta, values):
        return jnp.zeros_like(theta)  # the surrogate gradient of this iteration

    def _remember(self, state, surrogate_grad):
        return surrogate_grad

    def _ask(self, state, key, surrogate_grad):
        return jnp.zeros((0, state.mean.shape[0]), state.mean.dtype), ()

    def tell(self, state: State, candidates, fitness) -> tuple[State, Info]:
        direction = state.memory
        usable = jnp.all(jnp.isfinite(direction)) & jnp.any(direction != 0)
        direction = jnp.where(usable, direction, 0.0)
        rule = updates.make_rule(self.update, self.layers)
        step, update_state = rule.update(-direction, state.update_state, state.mean)
        update_state = where_tree(usable, update_state, state.update_state)
        info = Info(
            expected_fitness=jnp.array(jnp.nan, state.mean.dtype),
            best_fitness=jnp.array(-jnp.inf, state.mean.dtype),
            nonfinite=jnp.zeros((), jnp.int32),
            gradient_norm=jnp.linalg.norm(direction),
            skipped=~usable,
        )
        state = state._replace(
            mean=jnp.where(usable, state.mean + step, state.mean),
            update_state=update_state,
            iteration=state.iteration + 1,
        )
        return state, info
