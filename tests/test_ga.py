"""The genetic algorithm of Petroski Such et al. (2017): truncation, mutation, elitism."""

import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import GeneticAlgorithm


def test_elitism_best_never_gets_worse_and_parents_are_the_top_t():
    ga = GeneticAlgorithm(sigma=0.05, population_size=30, truncation=5)
    path = landscapes.get("narrowing-path")
    state = ga.init(jnp.array([-0.8, 0.05]), 0)
    previous = -np.inf
    for _ in range(30):
        candidates, state = ga.ask(state)
        fitness = path.fitness(candidates)
        np.testing.assert_array_equal(np.asarray(candidates[0]), np.asarray(state.mean))  # the elite
        state, info = ga.tell(state, candidates, fitness)
        elite_fitness = float(path.fitness(state.mean[None])[0])
        assert elite_fitness >= previous
        previous = elite_fitness
        top = np.sort(np.asarray(fitness))[::-1][:5]
        np.testing.assert_allclose(np.sort(np.asarray(path.fitness(state.memory.individuals)))[::-1], top)
    assert previous > float(path.fitness(jnp.array([[-0.8, 0.05]]))[0])


def test_children_are_mutated_parents():
    ga = GeneticAlgorithm(sigma=0.1, population_size=20_001, truncation=1)
    state = ga.init(jnp.array([0.3, -0.2]), 0)
    candidates, _ = ga.ask(state)
    offsets = np.asarray(candidates[1:]) - np.array([0.3, -0.2])
    np.testing.assert_allclose(offsets.std(axis=0), [0.1, 0.1], rtol=0.03)
    np.testing.assert_allclose(offsets.mean(axis=0), [0, 0], atol=0.003)


def test_non_finite_individuals_are_never_selected():
    ga = GeneticAlgorithm(sigma=0.1, population_size=4, truncation=2)
    state = ga.init(jnp.zeros(2), 0)
    candidates, state = ga.ask(state)
    new, info = ga.tell(state, candidates, jnp.array([0.0, jnp.nan, jnp.inf, 1.0]))
    np.testing.assert_array_equal(np.asarray(new.mean), np.asarray(candidates[3]))
    np.testing.assert_array_equal(np.asarray(new.memory.individuals), np.asarray(candidates[jnp.array([3, 0])]))
    assert int(info.nonfinite) == 2


def test_update_rule_flags_do_not_apply():
    assert GeneticAlgorithm().config()["learning_rate"] is None
    with pytest.raises(optimizers.OptimizerError, match="truncation"):
        GeneticAlgorithm(population_size=10, truncation=11)
