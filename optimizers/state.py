"""The state every optimizer keeps, and what every tell records (``tallied``): one type for all
algorithms, each piece a pytree of arrays, so that a fused run vmaps it and a checkpoint
flattens it (in field order: the order a checkpoint keeps). ``optimizers.base`` is the contract
that fills it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers.shaping import tree_sum


class NoParams(NamedTuple):
    """An algorithm without swept hyperparameters beyond the update rule's."""


class State(NamedTuple):
    """One state type for every algorithm; what differs is typed by the algorithm that owns it:
    ``params`` is an instance of its ``Params`` (a NamedTuple), ``pending`` and ``memory`` of
    the types its ``sample`` and ``start`` return (e.g. ``asebo.ASEBOPending``,
    ``dgs_es.DirectionalMemory``). Everything is a pytree of arrays, so a fused run vmaps it."""

    mean: Any  # (n,) the current parameters: the search distribution's mean
    key: Any  # the run's PRNG key: iteration t draws from fold_in(key, t), or hashes (key, t)
    params: Any  # the algorithm's Params: swept hyperparameters other than the update rule's
    update_state: Any  # optax state; holds learning_rate (and momentum) as injected values
    pending: Any  # what ask leaves for tell (e.g. the noise of the candidates)
    memory: Any  # what an algorithm keeps across iterations (e.g. Guided-ES's gradients)
    iteration: Any  # completed tells
    evaluations: Any  # fitness evaluations consumed so far
    best_theta: Any  # best candidate seen (finite fitness only)
    best_fitness: Any


class Info(NamedTuple):
    expected_fitness: Any  # mean of the population's finite fitness values
    best_fitness: Any  # best finite fitness of this population (-inf if none)
    nonfinite: Any  # how many fitness values were NaN or infinite
    gradient_norm: Any  # norm of the ascent direction used
    skipped: Any  # True when no fitness was finite (or the direction was unusable) and nothing moved


def cleaned(fitness, finite, xp=jnp):
    """The non-finite policy: each NaN or infinite value replaced by the worst finite one of the
    population, so it ranks last and pulls nothing towards itself (``xp``: jnp, or numpy for an
    optimizer that is not pure JAX)."""
    return xp.where(finite, fitness, xp.min(xp.where(finite, fitness, xp.inf), initial=xp.inf))


def usable(direction):
    """Whether a direction (a surrogate gradient) can steer: finite, and not all zero."""
    return jnp.all(jnp.isfinite(direction)) & jnp.any(direction != 0)


def where_tree(condition, new, old):
    """``new`` where ``condition`` holds, else ``old``, leaf by leaf of two pytrees of one shape:
    how a tell that must not move (no finite fitness, an unusable direction) keeps its state."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(condition, a, b), new, old)


def tallied(state: State, candidates, fitness, gradient_norm, moved) -> tuple[State, Info]:
    """What every tell records, whatever its update: counters, the best finite candidate seen,
    and the population's Info (its expected fitness is the mean of the finite values); ``moved``:
    whether the update was taken (``Info.skipped`` is its negation)."""
    if not fitness.shape[0]:  # no population (a step on the guide alone): nothing ranked or counted
        info = Info(expected_fitness=jnp.array(jnp.nan, state.mean.dtype),
                    best_fitness=jnp.array(-jnp.inf, state.mean.dtype), nonfinite=jnp.zeros((), jnp.int32),
                    gradient_norm=gradient_norm, skipped=~moved)
        return state._replace(iteration=state.iteration + 1), info
    finite = jnp.isfinite(fitness)
    any_finite = jnp.any(finite)
    ranked = jnp.where(finite, fitness, -jnp.inf)
    best_index = jnp.argmax(ranked)  # the first of equals
    improved = ranked[best_index] > state.best_fitness
    count = jnp.sum(finite)
    info = Info(
        expected_fitness=tree_sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(count, 1)
        + jnp.where(any_finite, 0.0, jnp.nan),
        best_fitness=ranked[best_index],
        nonfinite=fitness.shape[0] - count,
        gradient_norm=gradient_norm,
        skipped=~moved,
    )
    state = state._replace(
        iteration=state.iteration + 1,
        evaluations=state.evaluations + fitness.shape[0],
        best_theta=jnp.where(improved, candidates[best_index], state.best_theta),
        best_fitness=jnp.where(improved, ranked[best_index], state.best_fitness),
    )
    return state, info
