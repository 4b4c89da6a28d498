"""CMA-ES through pycma: maximizes, honours our seed, leaves numpy's global generator alone."""

import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import CMAES, OptimizerError


def bowl():
    return landscapes.Landscape(
        name="bowl", description="-|x - 1|^2", dimension=5, start=(0.0,) * 5,
        fitness_fn=lambda thetas, key: -np.sum((np.asarray(thetas) - 1.0) ** 2, axis=-1), pure_jax=False,
    )


def test_maximizes_a_bowl_to_its_top():
    record = optimizers.run(CMAES(sigma=0.5), bowl(), 150, seed=0)
    np.testing.assert_allclose(record.final_mean, np.ones(5), atol=1e-3)
    assert record.final_fitness > -1e-5 and record.sigma[-1] < record.sigma[0]  # sigma adapts


def test_same_seed_same_run_and_numpys_global_generator_untouched():
    np.random.seed(123)
    expected = np.random.rand()
    np.random.seed(123)
    a = optimizers.run(CMAES(sigma=0.3, population_size=6), bowl(), 20, seed=4)
    b = optimizers.run(CMAES(sigma=0.3, population_size=6), bowl(), 20, seed=4)
    c = optimizers.run(CMAES(sigma=0.3, population_size=6), bowl(), 20, seed=5)
    assert np.random.rand() == expected  # nothing reseeded or consumed numpy's global stream
    np.testing.assert_array_equal(a.mean, b.mean)
    assert not np.array_equal(a.mean, c.mean)


def test_separable_variant_for_many_parameters():
    big = landscapes.Landscape(
        name="big-bowl", description="-|x|^2 in 200-D", dimension=200, start=(1.0,) * 200,
        fitness_fn=lambda thetas, key: -np.sum(np.asarray(thetas) ** 2, axis=-1), pure_jax=False,
    )
    record = optimizers.run(CMAES(sigma=0.5, diagonal=True), big, 60, seed=0)
    assert record.final_fitness > 0.5 * record.fitness[0]  # -|x|^2 rises from -200
    assert record.optimizer["diagonal"] is True


def test_non_finite_fitness_is_ranked_last():
    cma = CMAES(sigma=0.3, population_size=4)
    state = cma.init(np.zeros(2), 0)
    candidates, state = cma.ask(state)
    state, info = cma.tell(state, candidates, np.array([1.0, np.nan, np.inf, 0.5]))
    assert info.nonfinite == 2 and np.all(np.isfinite(state.mean))
    np.testing.assert_array_equal(state.best_theta, candidates[0])


def test_bad_values():
    with pytest.raises(optimizers.OptimizerError, match="sigma"):
        CMAES(sigma=0.0)
    with pytest.raises(optimizers.OptimizerError, match="population_size"):
        CMAES(population_size=1)


def test_a_population_pycma_cannot_work_with_is_one_clear_error():
    """pycma's selective mirroring fails at population 2 in thousands of dimensions: an
    OptimizerError naming the setting, not pycma's traceback."""
    from sigmascope import landscapes

    big = landscapes.get("least-squares")  # 1000 dimensions
    with pytest.raises(OptimizerError, match="population_size=2"):
        optimizers.run(CMAES(sigma=0.01, population_size=2), big, 5, seed=0)


def test_the_mean_learning_rate_moves_the_mean_part_of_the_way():
    """c_m (pycma's CMA_cmean, Kurenkov & Maksudov's learning rate for CMA-ES): from the same
    population, the mean moves c_m of the way to the recombined point."""
    moved = {}
    for cmean in (1.0, 0.25):
        cma = CMAES(sigma=0.3, population_size=6, mean_learning_rate=cmean)
        state = cma.init(np.zeros(5), 7)
        candidates, state = cma.ask(state)
        state, _ = cma.tell(state, candidates, bowl().fitness(candidates))
        moved[cmean] = np.asarray(state.mean)
    np.testing.assert_allclose(moved[0.25], 0.25 * moved[1.0], rtol=1e-12)
    assert np.linalg.norm(moved[1.0]) > 0.01
    with pytest.raises(OptimizerError, match="mean_learning_rate"):
        CMAES(mean_learning_rate=0.0)
    assert CMAES(mean_learning_rate=0.5).config()["mean_learning_rate"] == 0.5
