"""A genetic algorithm as in Petroski Such, Madhavan, Conti, Lehman, Stanley & Clune (2017),
"Deep Neuroevolution", Algorithm 1, the GA Lehman et al. (2018) compare ES against.

Each generation keeps the top T individuals (truncation selection) as parents; the next
generation is the elite (the best individual so far, unchanged: elitism) plus N - 1 children,
each a uniformly chosen parent plus Gaussian mutation of fixed sigma. There is no crossover and
no gradient. The first generation mutates copies of theta0.

Run records read the elite as the "mean": it is the GA's answer, the individual whose fitness
is recorded as the fitness at the mean. Expected fitness is the generation's mean fitness.
Such et al. re-evaluate the top candidates to pick the elite on noisy tasks; here the elite is
re-evaluated every generation as part of the population, so on a stochastic landscape it must
keep winning to stay. Units: sigma in parameter units (Lehman et al.: 0.00224 for the humanoid).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers.base import Info, Optimizer, OptimizerError, State, check_positive, tallied


class Parents(NamedTuple):
    individuals: jnp.ndarray  # (T, n), best first


@dataclasses.dataclass(frozen=True)
class GeneticAlgorithm(Optimizer):
    name: ClassVar[str] = "ga"
    description: ClassVar[str] = (
        "genetic algorithm (Petroski Such et al. 2017): truncation, Gaussian mutation, elitism"
    )
    swept: ClassVar[tuple[str, ...]] = ("sigma",)
    uses_update_rule: ClassVar[bool] = False

    sigma: float = 0.02
    population_size: int = 100  # N, the elite included
    truncation: int = 20  # T, parents kept each generation

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.population_size, int) or self.population_size < 2:
            raise OptimizerError(f"population_size must be an integer >= 2, got {self.population_size!r}")
        if not isinstance(self.truncation, int) or not 1 <= self.truncation <= self.population_size:
            raise OptimizerError(
                f"truncation must be an integer in [1, population_size], got {self.truncation!r}"
            )

    def check_hyperparameters(self, values):
        if "sigma" in values:
            check_positive("sigma", values["sigma"])

    def population_size_for(self, dimension: int) -> int:
        return self.population_size

    def sigma_of(self, state: State):
        return state.params["sigma"]

    def _initial_pending(self, theta, dimension):
        return ()

    def _initial_memory(self, theta, values):
        return Parents(jnp.broadcast_to(theta, (self.truncation, theta.shape[0])))

    def _ask(self, state, key, surrogate_grad):
        choice_key, mutation_key = jax.random.split(key)
        parents = state.memory.individuals
        chosen = jax.random.randint(choice_key, (self.population_size - 1,), 0, self.truncation)
        noise = jax.random.normal(mutation_key, (self.population_size - 1, state.mean.shape[0]), state.mean.dtype)
        children = parents[chosen] + state.params["sigma"] * noise
        return jnp.concatenate([state.mean[None], children]), ()

    def tell(self, state: State, candidates, fitness) -> tuple[State, Info]:
        candidates, fitness = self._validated(state, candidates, fitness)
        finite = jnp.isfinite(fitness)
        ranked = jnp.where(finite, fitness, -jnp.inf)  # non-finite individuals are never selected
        # Stable order: on ties the earlier candidate (the elite first) wins.
        order = jnp.argsort(-ranked, stable=True)
        any_finite = jnp.any(finite)
        elite = jnp.where(any_finite, candidates[order[0]], state.mean)
        parents = jnp.where(any_finite, candidates[order[: self.truncation]], state.memory.individuals)
        state, info = tallied(state, candidates, fitness, jnp.zeros((), state.mean.dtype))
        return state._replace(mean=elite, memory=Parents(parents)), info
