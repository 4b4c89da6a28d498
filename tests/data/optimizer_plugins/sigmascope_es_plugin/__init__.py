"""A plug-in optimizer, as an installed package brings one (the entry point in
``sigmascope_es_plugin-0.3.dist-info/entry_points.txt``): the (1+lambda)-ES with the 1/5 success
rule of docs/extending.md, "Add an optimizer" (Beyer & Schwefel 2002, "Evolution strategies: a
comprehensive introduction", sections 3 and 4.1)."""

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers.base import Optimizer, check_positive, hyperparameter, population, within


class Parent(NamedTuple):
    sigma: jnp.ndarray  # the adapted mutation strength (parameter units)
    fitness: jnp.ndarray  # the parent's fitness (-inf before the first generation)


@dataclasses.dataclass(frozen=True)
class OnePlusLambda(Optimizer):
    """lambda mutations of the parent; the best replaces it when at least as fit, and sigma grows
    by ``adaptation`` after a success and shrinks by adaptation^(1/4) after a failure."""

    name: ClassVar[str] = "one-plus-lambda"
    description: ClassVar[str] = "(1+lambda)-ES with the 1/5 success rule (Beyer & Schwefel 2002), a plug-in"
    uses_update_rule: ClassVar[bool] = False  # it selects: no gradient for an update rule to follow

    sigma: float = hyperparameter(0.1, "initial mutation strength (parameter units)", swept=True,
                                  check=check_positive)
    population_size: int = population(8, "lambda, mutations per generation")
    adaptation: float = hyperparameter(1.5, "factor on sigma after a success, in (1, 4]",
                                       check=within(1.0, 4.0, low_open=True))

    def start(self, theta, values):
        return Parent(jnp.asarray(values["sigma"], theta.dtype), jnp.array(-jnp.inf, theta.dtype))

    def sample(self, state, key, guide):
        z = jax.random.normal(key, (self.population_size, state.mean.shape[0]), state.mean.dtype)
        return state.mean + state.memory.sigma * z, ()

    def evolve(self, state, candidates, fitness, finite):
        best = jnp.argmax(jnp.where(finite, fitness, -jnp.inf))
        success = finite[best] & (fitness[best] >= state.memory.fitness)
        sigma = state.memory.sigma * jnp.where(success, self.adaptation, self.adaptation ** -0.25)
        parent = Parent(sigma, jnp.where(success, fitness[best], state.memory.fitness))
        return jnp.where(success, candidates[best], state.mean), parent

    def sigma_of(self, state):
        return state.memory.sigma
