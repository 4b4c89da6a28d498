"""The genetic algorithm of Petroski Such et al. (2017): truncation, mutation, elitism."""

import jax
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


def test_the_elite_is_picked_by_the_mean_of_its_reevaluations():
    """Such et al.'s protocol: K candidates (the elite first) re-evaluated E times ride at the head
    of the next batch; the best mean, not the luckiest single value, becomes the elite."""
    ga = GeneticAlgorithm(sigma=0.1, population_size=5, truncation=2, elite_candidates=2, elite_episodes=3)
    assert ga.population_size_for(2) == 2 * 3 + 4
    state = ga.init(jnp.zeros(2), 0)
    state = state._replace(mean=jnp.array([1.0, 1.0]),
                           memory=state.memory._replace(candidates=jnp.array([[1.0, 1.0], [2.0, 2.0]])))
    candidates, state = ga.ask(state)
    np.testing.assert_array_equal(np.asarray(candidates[:6]), [[1, 1]] * 3 + [[2, 2]] * 3)
    np.testing.assert_array_equal(np.asarray(candidates[0]), np.asarray(state.mean))
    # candidate 1 has the best single value (5) but the lower mean; child 2 the best value of all
    fitness = jnp.array([1.0, 1.0, 1.0, 5.0, -4.0, -4.0, 0.0, 0.5, 9.0, jnp.nan])
    new, info = ga.tell(state, candidates, fitness)
    np.testing.assert_array_equal(np.asarray(new.mean), [1.0, 1.0])  # the mean 1 beats the mean -1
    children = np.asarray(candidates[6:])
    np.testing.assert_array_equal(np.asarray(new.memory.individuals), [[1.0, 1.0], children[2]])
    np.testing.assert_array_equal(np.asarray(new.memory.candidates), [[1.0, 1.0], children[2]])
    assert int(info.nonfinite) == 1
    # the lucky child is re-evaluated next; a non-finite value among its episodes ranks it last
    candidates, new = ga.ask(new)
    again, _ = ga.tell(new, candidates, jnp.array([1.0, 1.0, 1.0, 50.0, jnp.inf, 50.0, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(again.mean), [1.0, 1.0])


def test_reevaluations_are_counted_and_fused_runs_match_ask_tell():
    noisy = landscapes.Landscape(
        name="noisy-bowl", description="-|x - 1|^2 + noise", dimension=3, start=(0.0, 0.0, 0.0),
        deterministic=False,
        fitness_fn=lambda thetas, key: -jnp.sum((thetas - 1.0) ** 2, axis=-1)
        + 0.5 * jax.random.normal(key, thetas.shape[:-1]))
    ga = GeneticAlgorithm(sigma=0.2, population_size=12, truncation=3, elite_candidates=3, elite_episodes=4)
    stepped = optimizers.run(ga, noisy, 25, seed=1)
    fused = optimizers.run_fused(ga, noisy, 25, seeds=[1])[0]
    assert stepped.optimizer["population_size"] == 3 * 4 + 11
    assert int(stepped.evaluations[-1]) == 25 * (3 * 4 + 11)
    np.testing.assert_allclose(fused.final_mean, stepped.final_mean, rtol=1e-9)
    assert np.linalg.norm(stepped.final_mean - 1.0) < 0.5 * np.linalg.norm(np.ones(3))  # it found the bowl
