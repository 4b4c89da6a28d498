"""ASEBO (optimizers/asebo.py): its PCA, its mixture-corrected estimator, evosax's ASEBO as a
reference, and the paper's claim on a function of low effective dimension. The registry-driven
contract tests (ask/tell, fused, determinism) are in test_optimizers.py."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from needed_tools import require_module
from scipy import stats

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import ASEBO, OpenES, OptimizerError
from sigmascope.optimizers.asebo import ASEBOMemory, active_subspace


@functools.cache
def compiled(optimizer):
    """(ask, tell) of ``optimizer`` jitted: one compilation each instead of one per operation."""
    return jax.jit(optimizer.ask), jax.jit(optimizer.tell)


subspace_of = jax.jit(active_subspace)


def buffer_of_rank(rank, rows, dimension, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((rows, rank)) @ rng.standard_normal((rank, dimension))


def projector(basis):
    basis = np.asarray(basis)
    return basis @ basis.T


@pytest.mark.parametrize("rows, dimension", [(20, 50), (30, 10)], ids=["gram", "covariance"])
def test_the_subspace_of_a_buffer_of_known_rank_has_that_dimension(rows, dimension):
    """(c) Gradients spanning r dimensions give k = r at epsilon 0.995, U spans their row space,
    whichever of the two eigen-decompositions (Gram m x m for m <= n, covariance n x n) runs."""
    for rank in (1, 3, 4):
        gradients = buffer_of_rank(rank, rows, dimension, seed=rank)
        weights = 0.99 ** np.arange(rows)
        basis, k = subspace_of(jnp.asarray(gradients), jnp.asarray(weights), 0.995)
        assert int(k) == rank
        _, _, vt = np.linalg.svd(gradients)
        np.testing.assert_allclose(projector(basis), vt[:rank].T @ vt[:rank], atol=1e-9)
        np.testing.assert_allclose(np.asarray(basis).T @ np.asarray(basis), np.diag(np.arange(basis.shape[1]) < rank),
                                   atol=1e-9)


def test_the_threshold_counts_the_components_that_explain_that_share():
    """Orthogonal rows whose squared norms are 90 %, 9 % and 1 % of the total."""
    rows = np.sqrt([0.9, 0.09, 0.01])[:, None] * np.eye(3, 8)
    for threshold, expected in [(0.85, 1), (0.95, 2), (0.99, 2), (0.995, 3), (1.0, 3)]:
        _, k = subspace_of(jnp.asarray(rows), jnp.ones(3), threshold)
        assert int(k) == expected, threshold
    _, k = subspace_of(jnp.zeros((3, 8)), jnp.ones(3), 0.995)
    assert int(k) == 0


def subspace_state(optimizer, gradients, dimension, probability=-1.0):
    """A state past the warm-up whose buffer holds ``gradients``."""
    state = optimizer.init(jnp.zeros(dimension), 0)
    memory = ASEBOMemory(jnp.asarray(gradients), jnp.asarray(len(gradients), jnp.int32),
                         jnp.asarray(probability, jnp.float64))
    return state._replace(memory=memory, iteration=jnp.asarray(optimizer.warmup, jnp.int32))


def test_the_mixture_corrected_estimate_is_unbiased():
    """On a linear fitness c . theta the estimate averages to c, whatever p and U, though the
    sampling is far from isotropic (the paper's uncorrected estimate would average S c)."""
    dimension, rank, pairs = 12, 3, 20_000
    asebo = ASEBO(sigma=0.1, population_size=2 * pairs, shaping="none", update="sgd", learning_rate=1.0,
                  history=rank, warmup=0)
    state = subspace_state(asebo, buffer_of_rank(rank, rank, dimension), dimension, probability=0.3)
    c = np.random.default_rng(1).standard_normal(dimension)
    ask, tell = compiled(asebo)
    candidates, state = ask(state)
    pending = state.pending
    assert int(pending.rank) == rank
    assert abs(float(np.mean(pending.complement)) - 0.3) < 0.02
    directions = np.asarray(pending.directions)
    inside = directions @ projector(asebo.subspace(state)[0])
    drawn = np.asarray(pending.complement)
    np.testing.assert_allclose(inside[drawn], 0.0, atol=1e-9)  # each direction lies wholly in one part
    np.testing.assert_allclose(inside[~drawn], directions[~drawn], atol=1e-9)
    assert abs(np.mean(np.sum(directions**2, axis=1)) / dimension - 1) < 0.02  # |d| ~ chi(n)
    new, _ = tell(state, candidates, candidates @ c)
    estimate = np.asarray(new.mean - state.mean)
    assert np.linalg.norm(estimate - c) < 0.1 * np.linalg.norm(c)


def test_the_warm_up_is_openai_es():
    asebo = ASEBO(sigma=0.2, population_size=8, shaping="none", update="sgd", learning_rate=1.0)
    state = asebo.init(jnp.array([0.3, -0.1, 0.5]), 4)
    ask, tell = compiled(asebo)
    candidates, state = ask(state)
    np.testing.assert_allclose(candidates[:4] + candidates[4:], np.tile(2 * state.mean, (4, 1)), atol=1e-12)
    fitness = -jnp.sum((candidates - 1.0) ** 2, axis=1)
    new, _ = tell(state, candidates, fitness)
    eps = np.asarray(candidates[:4] - state.mean) / 0.2
    expected = (np.asarray(fitness[:4] - fitness[4:]) @ eps) / (2 * 4 * 0.2)
    np.testing.assert_allclose(np.asarray(new.mean - state.mean), expected, rtol=1e-12)
    np.testing.assert_allclose(new.memory.gradients[0], expected, rtol=1e-12)
    assert int(new.memory.count) == 1 and float(new.memory.probability) < 0  # not adapted in the warm-up


def test_the_exploration_probability_follows_where_the_gradient_lies():
    """A gradient inside U: the complement's pairs see nothing and p falls to its floor; a
    gradient outside U: p rises to 1 - floor."""
    dimension, rank = 10, 2
    gradients = buffer_of_rank(rank, rank, dimension)
    asebo = ASEBO(sigma=0.1, population_size=40, shaping="none", history=rank, warmup=0, exploration_floor=0.1)
    _, _, vt = np.linalg.svd(gradients)
    ask, tell = compiled(asebo)
    for c, expected in [(vt[0] + vt[1], 0.0), (vt[2] - vt[5], 1.0)]:
        state = subspace_state(asebo, gradients, dimension)
        np.testing.assert_allclose(float(asebo.complement_probability(state, jnp.asarray(rank))), 0.8)  # (n - k) / n
        candidates, state = ask(state)
        new, _ = tell(state, candidates, candidates @ c)
        assert float(new.memory.probability) == pytest.approx(expected, abs=1e-9)
        clipped = asebo.complement_probability(new, jnp.asarray(rank))
        assert float(clipped) == pytest.approx(min(max(expected, 0.1), 0.9))


def test_non_finite_fitness_never_reaches_the_buffer():
    asebo = ASEBO(sigma=0.1, population_size=6)
    state = asebo.init(jnp.zeros(3), 0)
    ask, tell = compiled(asebo)
    candidates, state = ask(state)
    new, info = tell(state, candidates, jnp.array([1.0, jnp.nan, 3.0, jnp.inf, 0.5, 2.0]))
    assert int(info.nonfinite) == 2 and np.all(np.isfinite(np.asarray(new.memory.gradients)))
    skipped, info = tell(state, candidates, jnp.full(6, jnp.nan))
    assert bool(info.skipped)
    for a, b in zip(jax.tree_util.tree_leaves(skipped.memory), jax.tree_util.tree_leaves(state.memory)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("kwargs, message", [
    ({"population_size": 7}, "even integer"),
    ({"history": 0}, "history"),
    ({"warmup": -1}, "warmup"),
    ({"explained_variance": 0.0}, "explained_variance"),
    ({"explained_variance": 1.5}, "explained_variance"),
    ({"gradient_decay": 0.0}, "gradient_decay"),
    ({"exploration_floor": 0.6}, "exploration_floor"),
    ({"sigma": -0.1}, "sigma"),
    ({"shaping": "ranks"}, "unknown shaping"),
])
def test_bad_hyperparameters_are_rejected(kwargs, message):
    with pytest.raises(OptimizerError, match=message):
        ASEBO(**kwargs)


def test_swept_hyperparameters_vary_per_run_in_one_call():
    asebo = ASEBO(population_size=10, warmup=3)
    records = optimizers.run_fused(asebo, landscapes.get("donut"), 8, seeds=[0, 0, 0],
                                   explained_variance=[0.5, 0.995, 0.995], exploration_floor=[0.1, 0.3, 0.3],
                                   gradient_decay=[0.9, 0.99, 0.99])
    assert [r.optimizer["explained_variance"] for r in records] == [0.5, 0.995, 0.995]
    assert [r.optimizer["exploration_floor"] for r in records] == [0.1, 0.3, 0.3]
    np.testing.assert_array_equal(records[1].mean, records[2].mean)
    assert not np.array_equal(records[0].mean, records[1].mean)  # the values reached the state


# (a) against evosax's ASEBO


def evosax_final_costs(cost, dimension, population, sigma, learning_rate, generations, seeds, subspace_dims):
    """evosax's ASEBO (it minimizes) from the origin: the cost of its mean after ``generations``.
    Its std is the perturbation's whole length (the covariance has trace 1), so sigma sqrt(n)."""
    import optax
    from evosax.algorithms import ASEBO as EvosaxASEBO

    strategy = EvosaxASEBO(population_size=population, solution=jnp.zeros(dimension), subspace_dims=subspace_dims,
                           optimizer=optax.adam(learning_rate),
                           std_schedule=optax.constant_schedule(sigma * np.sqrt(dimension)))
    params = strategy.default_params

    def run(seed):
        state = strategy.init(jax.random.key(seed), jnp.zeros(dimension), params)

        def generation(state, key):
            ask_key, tell_key = jax.random.split(key)
            population, state = strategy.ask(ask_key, state, params)
            state, _ = strategy.tell(tell_key, population, cost(population), state, params)
            return state, None

        state, _ = jax.lax.scan(generation, state, jax.random.split(jax.random.key(1000 + seed), generations))
        return cost(state.mean)

    return np.asarray(jax.jit(jax.vmap(run))(jnp.asarray(seeds)))


def sigmascope_final_costs(cost, dimension, population, sigma, learning_rate, generations, seeds, warmup):
    landscape = landscapes.Landscape(name="benchmark", description="cost to minimize, negated", dimension=dimension,
                                     start=(0.0,) * dimension, fitness_fn=lambda thetas, key: -cost(thetas))
    # As evosax: raw fitness, the estimate rescaled to length n before Adam.
    asebo = ASEBO(sigma=sigma, population_size=population, learning_rate=learning_rate, update="adam",
                  shaping="none", normalize=True, warmup=warmup)
    return np.array([-r.final_fitness for r in optimizers.run_fused(asebo, landscape, generations, seeds=seeds)])


def assert_same_distribution(ours, theirs):
    """Each median inside the other's interquartile range (a shift of half an IQR fails), and a
    two-sided Mann-Whitney U test that does not reject at 0.01 (final values are skewed, so a
    rank test rather than a t-test)."""
    for a, b in ((ours, theirs), (theirs, ours)):
        low, high = np.percentile(b, [25, 75])
        assert low <= np.median(a) <= high, (np.median(ours), np.median(theirs), ours, theirs)
    assert stats.mannwhitneyu(ours, theirs, alternative="two-sided").pvalue > 0.01


def sphere(x):
    return jnp.sum((x - 1.0) ** 2, axis=-1)


def rosenbrock(x):
    return jnp.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2, axis=-1)


@pytest.mark.parametrize("cost, learning_rate, generations", [
    pytest.param(sphere, 0.05, 200, id="sphere"),
    pytest.param(rosenbrock, 0.02, 300, id="rosenbrock", marks=pytest.mark.slow),
])
def test_final_values_match_evosax_asebo(cost, learning_rate, generations):
    """20 dimensions, 20 candidates, sigma 0.05 per coordinate, Adam, 30 seeds each. evosax's
    fixed subspace of 5 dimensions (a buffer of 6 gradients, 6 warm-up generations) against
    ours chosen by epsilon = 0.995 from 20 gradients after the same 6 warm-up iterations."""
    require_module("evosax", "dev")
    # 30 seeds, not 10: with 10 the medians moved by half an IQR between two CPUs (their rounding
    # differs, and 200 generations amplify it), though the runs were equally good on both.
    seeds = list(range(30))
    settings = dict(dimension=20, population=20, sigma=0.05, learning_rate=learning_rate, generations=generations,
                    seeds=seeds)
    theirs = evosax_final_costs(cost, subspace_dims=5, **settings)
    ours = sigmascope_final_costs(cost, warmup=6, **settings)
    start = float(cost(jnp.zeros(20)))
    assert np.median(ours) < 0.9 * start and np.median(theirs) < 0.9 * start  # both went somewhere
    assert_same_distribution(ours, theirs)


# (b) the paper's claim: fewer evaluations where the gradients live in a low-dimensional subspace


def test_fewer_evaluations_than_openai_es_on_a_quadratic_of_low_effective_dimension():
    """f = -|A theta|^2 in n = 100 with A of rank 5 (a random 5-dimensional active subspace,
    curvatures 1 to 9): ASEBO reaches 1e-3 of the starting value in fewer evaluations than
    OpenAI-ES with the same sigma (0.05), population (50) and learning rate (0.05), median over
    5 seeds. The step is ``normalized`` (length lr, as the authors' code normalises the
    estimate) for both, so that the comparison is of the estimates' directions."""
    dimension, active = 100, 5
    rng = np.random.default_rng(0)
    basis = np.linalg.qr(rng.standard_normal((dimension, active)))[0].T
    matrix = jnp.asarray(basis * np.linspace(1.0, 3.0, active)[:, None])
    start = 3.0 * rng.standard_normal(dimension)
    quadratic = landscapes.Landscape(name="low-rank-quadratic", description="-|A theta|^2, A of rank 5",
                                     dimension=dimension, start=tuple(start),
                                     fitness_fn=lambda thetas, key: -jnp.sum((thetas @ matrix.T) ** 2, axis=-1))
    target = 1e-3 * float(quadratic.fitness(jnp.asarray(start)[None])[0])
    shared = dict(sigma=0.05, population_size=50, learning_rate=0.05, update="normalized")
    evaluations = {}
    for name, optimizer in (("asebo", ASEBO(**shared)), ("openai-es", OpenES(**shared))):
        records = optimizers.run_fused(optimizer, quadratic, 300, seeds=range(5))
        reached = []
        for record in records:
            fitness = np.append(record.fitness, record.final_fitness)
            assert np.any(fitness >= target), name
            reached.append(int(np.argmax(fitness >= target)) * optimizer.population_size)
        evaluations[name] = np.median(reached)
    assert evaluations["asebo"] < 0.85 * evaluations["openai-es"], evaluations
