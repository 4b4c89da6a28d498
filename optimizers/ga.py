"""A genetic algorithm as in Petroski Such, Madhavan, Conti, Lehman, Stanley & Clune (2017),
"Deep Neuroevolution", Algorithm 1, the GA Lehman et al. (2018) compare ES against.

Each generation keeps the top T individuals (truncation selection) as parents; the next
generation is the elite (the best individual so far, unchanged: elitism) plus N - 1 children,
each a uniformly chosen parent plus Gaussian mutation of fixed sigma. There is no crossover and
no gradient. The first generation mutates copies of theta0.

Run records read the elite as the "mean": it is the GA's answer, the individual whose fitness
is recorded as the fitness at the mean. Expected fitness is the generation's mean fitness.

On noisy tasks Such et al. pick the elite by re-evaluation: the top 10 individuals of a
generation (the previous elite among them) get 30 more episodes each, and the best mean wins.
``elite_episodes`` E > 1 does that, for ``elite_candidates`` K individuals. Because ask/tell
evaluates one batch per generation, the re-evaluation of generation g's candidates rides in
generation g + 1's batch: its first K x E rows are E copies of each candidate (the elite first),
then come the N - 1 children of generation g's parents. Tell picks the elite among the
candidates by the mean of their E values (a non-finite value ranks the candidate last), keeps it
and the best T - 1 children as parents, and names it and the best K - 1 children as the next
candidates. Every re-evaluation is an evaluation, counted as such. With E = 1 (the default)
there is no re-evaluation: the elite is candidate 0 of the next generation, evaluated once
among the children, and must keep winning to stay.

Units: sigma in parameter units (Lehman et al.: 0.00224 for the humanoid).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers.base import Optimizer, OptimizerError, check_positive, hyperparameter, integer, where_tree


class Parents(NamedTuple):
    individuals: jnp.ndarray  # (T, n), best first
    candidates: jnp.ndarray  # (K, n): re-evaluated in the next batch to pick the elite (elite first)


@dataclasses.dataclass(frozen=True)
class GeneticAlgorithm(Optimizer):
    name: ClassVar[str] = "ga"
    uses_update_rule: ClassVar[bool] = False

    sigma: float = hyperparameter(0.02, "mutation spread (parameter units)", swept=True, check=check_positive)
    population_size: int = hyperparameter(100, "N, the elite included", flag="--population", check=integer(2))
    truncation: int = hyperparameter(20, "T, parents kept per generation")
    elite_candidates: int = hyperparameter(10, "K, individuals re-evaluated to pick the elite (Such et al.: 10)")
    elite_episodes: int = hyperparameter(1, "E, evaluations of each; 1 turns re-evaluation off (Such et al.: 30)",
                                         check=integer(1))

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.truncation, int) or not 1 <= self.truncation <= self.population_size:
            raise OptimizerError(
                f"truncation must be an integer in [1, population_size], got {self.truncation!r}"
            )
        # the candidates are the elite and K - 1 children, so K <= N (it matters only when they are re-evaluated)
        most = self.population_size if self.reevaluates else max(self.population_size, self.elite_candidates)
        if not isinstance(self.elite_candidates, int) or not 1 <= self.elite_candidates <= most:
            raise OptimizerError(
                f"elite_candidates must be an integer in [1, population_size], got {self.elite_candidates!r}"
            )

    @property
    def reevaluates(self) -> bool:
        return self.elite_episodes > 1

    @property
    def reevaluations(self) -> int:
        """Rows of a batch that re-evaluate the elite's candidates (K x E, or 0)."""
        return self.elite_candidates * self.elite_episodes if self.reevaluates else 0

    def population_size_for(self, dimension: int) -> int:
        """The batch: the re-evaluations (if any), then the elite (if not re-evaluated) and N - 1 children."""
        return self.reevaluations + (self.population_size - 1 if self.reevaluates else self.population_size)

    def start(self, theta, values):
        kept = self.elite_candidates if self.reevaluates else 1  # unused without re-evaluation
        return Parents(jnp.broadcast_to(theta, (self.truncation, theta.shape[0])),
                       jnp.broadcast_to(theta, (kept, theta.shape[0])))

    def sample(self, state, key, guide):
        """The re-evaluations (or the elite), then N - 1 mutated children of uniform parents."""
        choice_key, mutation_key = jax.random.split(key)
        parents = state.memory.individuals
        chosen = jax.random.randint(choice_key, (self.population_size - 1,), 0, self.truncation)
        noise = jax.random.normal(mutation_key, (self.population_size - 1, state.mean.shape[0]), state.mean.dtype)
        children = parents[chosen] + state.params.sigma * noise
        if self.reevaluates:
            again = jnp.repeat(state.memory.candidates, self.elite_episodes, axis=0)
            return jnp.concatenate([again, children]), ()
        return jnp.concatenate([state.mean[None], children]), ()

    def evolve(self, state, candidates, fitness, finite):
        """The elite (the mean) and the next parents by truncation selection; a population with
        no finite fitness keeps the last ones."""
        ranked = jnp.where(finite, fitness, -jnp.inf)  # non-finite individuals are never selected
        if self.reevaluates:
            elite, parents, next_candidates = self._selected_by_reevaluation(state, candidates, ranked)
        else:
            # Stable order: on ties the earlier candidate (the elite first) wins.
            order = jnp.argsort(-ranked, stable=True)
            elite, parents = candidates[order[0]], candidates[order[: self.truncation]]
            next_candidates = state.memory.candidates
        memory = where_tree(jnp.any(finite), Parents(parents, next_candidates), state.memory)
        return elite, memory

    def _selected_by_reevaluation(self, state, candidates, ranked):
        """(elite, parents, next candidates): the elite is the candidate of the best mean over its
        E re-evaluations (any non-finite value makes the mean -inf); parents and the next
        candidates are the elite and the best children by their one evaluation."""
        count, episodes = self.elite_candidates, self.elite_episodes
        means = jnp.mean(ranked[: self.reevaluations].reshape(count, episodes), axis=1)
        elite = state.memory.candidates[jnp.argmax(means)]  # the first of equals: the old elite
        children = candidates[self.reevaluations:]
        best_children = children[jnp.argsort(-ranked[self.reevaluations:], stable=True)]
        parents = jnp.concatenate([elite[None], best_children[: self.truncation - 1]])
        next_candidates = jnp.concatenate([elite[None], best_children[: count - 1]])
        return elite, parents, next_candidates
