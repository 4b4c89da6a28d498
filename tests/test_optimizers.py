"""The optimizer contract, driven by the registry so every algorithm gets the same tests."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import FiniteDifference, OpenES, OptimizerError, run, shaping

ALL = [optimizers.resolve(name) for name in optimizers.names("ask-tell")]
DONUT = landscapes.get("donut")
PATH = landscapes.get("narrowing-path")


def small(cls):
    """A cheap instance of each registered optimizer."""
    if cls is OpenES:
        return OpenES(sigma=0.05, population_size=8, learning_rate=0.01, shaping="none")
    if cls is optimizers.GuidedES:
        return optimizers.GuidedES(sigma=0.05, population_size=4, learning_rate=0.01)
    if cls is optimizers.SurrogateDescent:
        return optimizers.SurrogateDescent(learning_rate=0.01)
    if cls is optimizers.CMAES:
        return optimizers.CMAES(sigma=0.05, population_size=8)
    return cls()


def ask(optimizer, state, landscape):
    """ask, with the landscape's surrogate gradient for the algorithms that use one."""
    if optimizer.uses_surrogate:
        return optimizer.ask(state, landscape.surrogate_gradient(state.mean))
    return optimizer.ask(state)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.name)
def test_ask_tell_loop_improves_and_counts(cls):
    optimizer = small(cls)
    state = optimizer.init(jnp.array([-0.8, 0.05]), seed=0)
    before = float(PATH.fitness(state.mean[None])[0])
    size = optimizer.population_size_for(2)
    for _ in range(50):
        candidates, state = ask(optimizer, state, PATH)
        assert candidates.shape == (size, 2)
        state, info = optimizer.tell(state, candidates, PATH.fitness(candidates))
    assert int(state.iteration) == 50 and int(state.evaluations) == 50 * size
    assert float(PATH.fitness(state.mean[None])[0]) > before
    assert float(state.best_fitness) >= float(info.best_fitness)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.name)
def test_fused_matches_ask_tell(cls):
    optimizer = small(cls)
    if not optimizer.jittable:
        with pytest.raises(OptimizerError, match="cannot be fused"):
            optimizers.run_fused(optimizer, DONUT, 5)
        return
    # Off the donut's axis of symmetry: there Adam would blow rounding noise up to full steps.
    start = [-0.6, 0.3]
    stepwise = optimizers.run(optimizer, DONUT, 40, seed=3, start=start)
    fused = optimizers.run_fused(optimizer, DONUT, 40, seeds=[3], starts=[start])[0]
    for key in ("mean", "fitness", "expected_fitness", "sigma", "evaluations", "final_mean"):
        np.testing.assert_allclose(getattr(fused, key), getattr(stepwise, key), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("cls", ALL, ids=lambda c: c.name)
def test_same_seed_same_record_bit_for_bit(cls):
    optimizer = small(cls)
    if optimizer.jittable:
        first = optimizers.run_fused(optimizer, DONUT, 30, seeds=[0, 1], population_every=10)
        again = optimizers.run_fused(optimizer, DONUT, 30, seeds=[0, 1], population_every=10)
    else:
        first = [optimizers.run(optimizer, DONUT, 30, seed=s, population_every=10) for s in (0, 1)]
        again = [optimizers.run(optimizer, DONUT, 30, seed=s, population_every=10) for s in (0, 1)]
    for a, b in zip(first, again):
        for key, value in a.arrays.items():
            if key != "wall_time":  # the only field that measures the machine, not the run
                np.testing.assert_array_equal(value, b.arrays[key], err_msg=key)


def test_fused_vmaps_across_seeds_and_sigmas():
    es = OpenES(population_size=20, learning_rate=0.005, update="adam", shaping="none")
    sigmas = [0.16, 0.16, 0.002, 0.002]
    records = optimizers.run_fused(es, DONUT, 20, seeds=[0, 1, 0, 1], sigma=sigmas)
    assert [r.optimizer["sigma"] for r in records] == sigmas
    assert [r.seed for r in records] == [0, 1, 0, 1]
    for record, sigma in zip(records, sigmas):
        assert np.all(record.sigma == sigma)
    # Different seeds differ; one seed alone equals its fused twin.
    assert not np.array_equal(records[0].mean, records[1].mean)
    alone = optimizers.run_fused(es, DONUT, 20, seeds=[1], sigma=[0.002])[0]
    np.testing.assert_allclose(alone.mean, records[3].mean, rtol=1e-12)


def test_fused_runs_several_landscapes_in_one_call():
    es = OpenES(sigma=0.1, population_size=10, learning_rate=0.01, shaping="none")
    names = ["gradient-cliff", "donut", "gradient-cliff"]
    records = optimizers.run_fused(es, [landscapes.get(n) for n in names], 15, seeds=[0, 0, 1])
    assert [r.landscape["name"] for r in records] == names
    alone = optimizers.run(es, landscapes.get("donut"), 15, seed=0)
    np.testing.assert_allclose(records[1].mean, alone.mean, rtol=1e-9)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: OpenES(sigma=0.0), "sigma must be a finite number > 0"),
        (lambda: OpenES(sigma=-1.0), "sigma must be a finite number > 0"),
        (lambda: OpenES(sigma=float("nan")), "sigma"),
        (lambda: OpenES(population_size=7), "even population"),
        (lambda: OpenES(population_size=1), "population_size"),
        (lambda: OpenES(learning_rate=float("inf")), "learning_rate"),
        (lambda: OpenES(learning_rate=float("nan")), "learning_rate"),
        (lambda: OpenES(momentum=1.0), "momentum must lie in"),
        (lambda: OpenES(shaping="ranks"), "unknown shaping"),
        (lambda: OpenES(update="rmsprop"), "unknown update rule"),
        (lambda: OpenES(update="adam", momentum=0.5), "momentum applies to the sgd"),
        (lambda: OpenES(weight_decay=-0.1), "weight_decay"),
        (lambda: FiniteDifference(epsilon=0.0), "epsilon"),
        (lambda: FiniteDifference(scheme="backward"), "unknown scheme"),
        (lambda: FiniteDifference(learning_rate=-0.1), "learning_rate"),
    ],
)
def test_bad_hyperparameters_are_rejected(make, message):
    with pytest.raises(OptimizerError, match=message):
        make()


def test_bad_swept_values_are_rejected_before_compiling():
    es = OpenES(population_size=4)
    with pytest.raises(OptimizerError, match="sigma"):
        optimizers.run_fused(es, DONUT, 5, seeds=[0, 1], sigma=[0.1, -0.1])
    with pytest.raises(OptimizerError, match="cannot override population_size"):
        es.init(jnp.zeros(2), 0, population_size=6)
    with pytest.raises(OptimizerError, match="one length"):
        optimizers.run_fused(es, DONUT, 5, seeds=[0, 1, 2], sigma=[0.1, 0.2])


def test_antithetic_pairs_mirror_each_other():
    es = OpenES(sigma=0.3, population_size=6)
    candidates, state = es.ask(es.init(jnp.array([0.2, -0.1]), 0))
    np.testing.assert_allclose(candidates[:3] + candidates[3:], np.tile(2 * state.mean, (3, 1)), atol=1e-12)


def test_non_finite_fitness_ranks_last_and_never_reaches_the_mean():
    es = OpenES(sigma=0.1, population_size=6, learning_rate=0.1, shaping="centered_ranks")
    state = es.init(jnp.zeros(2), 0)
    candidates, state = es.ask(state)
    fitness = jnp.array([1.0, jnp.nan, 3.0, jnp.inf, -jnp.inf, 2.0])
    new, info = es.tell(state, candidates, fitness)
    assert int(info.nonfinite) == 3 and not bool(info.skipped)
    assert np.all(np.isfinite(np.asarray(new.mean)))
    assert float(info.expected_fitness) == pytest.approx(2.0)  # mean of the finite values
    # Identical to telling the worst finite value in place of each non-finite one.
    cleaned = jnp.array([1.0, 1.0, 3.0, 1.0, 1.0, 2.0])
    reference, _ = es.tell(state, candidates, cleaned)
    np.testing.assert_array_equal(np.asarray(new.mean), np.asarray(reference.mean))
    np.testing.assert_array_equal(np.asarray(new.best_theta), np.asarray(candidates[2]))


def test_all_non_finite_skips_the_update():
    es = OpenES(sigma=0.1, population_size=4, learning_rate=0.1, update="adam")
    state = es.init(jnp.array([0.5, 0.5]), 0)
    candidates, state = es.ask(state)
    new, info = es.tell(state, candidates, jnp.full(4, jnp.nan))
    assert bool(info.skipped) and int(info.nonfinite) == 4
    np.testing.assert_array_equal(np.asarray(new.mean), np.asarray(state.mean))
    assert int(new.update_state.count) == int(state.update_state.count)


def test_finite_difference_skips_components_with_non_finite_fitness():
    fd = FiniteDifference(epsilon=1e-3, learning_rate=1.0)
    state = fd.init(jnp.zeros(2), 0)
    candidates, state = fd.ask(state)  # +e0, +e1, -e0, -e1
    new, info = fd.tell(state, candidates, jnp.array([1.0, jnp.nan, -1.0, 0.0]))
    np.testing.assert_allclose(np.asarray(new.mean), [1.0 / 1e-3, 0.0])
    assert int(info.nonfinite) == 1


def test_centered_ranks_match_scipy_rankdata():
    fitness = jax.random.normal(jax.random.key(0), (11,))
    expected = (stats.rankdata(np.asarray(fitness)) - 1) / 10 - 0.5
    np.testing.assert_allclose(np.asarray(shaping.centered_ranks(fitness)), expected, atol=1e-12)
    z = np.asarray(shaping.z_score(fitness))
    np.testing.assert_allclose(z, stats.zscore(np.asarray(fitness)), atol=1e-12)


def es_gradient(landscape, theta, sigma, population=200_000, seed=0):
    """One ES gradient estimate, read off an SGD step of learning rate 1."""
    es = OpenES(sigma=sigma, population_size=population, learning_rate=1.0, shaping="none")
    state = es.init(jnp.asarray(theta), seed)
    candidates, state = es.ask(state)
    new, _ = es.tell(state, candidates, landscape.fitness(candidates))
    return np.asarray(new.mean - state.mean)


def test_small_sigma_es_gradient_converges_to_the_true_gradient():
    """Lehman et al. 2018's validation: as sigma -> 0, ES estimates grad f itself."""
    landscape = landscapes.get("fleeting-peaks")
    theta = jnp.array([-0.45, 0.05])
    true = np.asarray(jax.grad(landscape.surrogate)(theta))
    errors = [np.linalg.norm(es_gradient(landscape, theta, s) - true) / np.linalg.norm(true)
              for s in (0.05, 0.005, 0.0005)]
    assert errors[0] > 0.2  # a wide distribution sees a different, smoothed gradient
    assert errors[-1] < 0.01
    assert errors[0] > errors[1] > errors[2]


def test_wide_es_sees_a_gradient_where_the_fitness_has_none():
    """Inside the donut's hole grad f = 0, yet sigma 0.16 points at the hole's centre."""
    true = np.asarray(jax.grad(DONUT.surrogate)(jnp.array([0.03, 0.0])))
    assert np.all(true == 0)
    estimate = es_gradient(DONUT, [0.03, 0.0], 0.16)
    assert estimate[0] < -0.1 and abs(estimate[1]) < 0.05


def test_finite_difference_is_exact_on_a_quadratic_and_momentum_is_heavy_ball():
    quadratic = landscapes.Landscape(
        name="quadratic", description="test bowl", dimension=3, start=(1.0, -2.0, 0.5),
        fitness_fn=lambda thetas, key: -jnp.sum((thetas - 1.0) ** 2 * jnp.array([1.0, 2.0, 3.0]), -1),
    )
    lr, mu = 0.05, 0.6
    fd = FiniteDifference(epsilon=1e-6, learning_rate=lr, momentum=mu)
    state = fd.init(jnp.asarray(quadratic.start), 0)
    theta, velocity = np.asarray(quadratic.start), np.zeros(3)
    for _ in range(10):
        candidates, state = fd.ask(state)
        state, _ = fd.tell(state, candidates, quadratic.fitness(candidates))
        gradient = -2 * (theta - 1.0) * np.array([1.0, 2.0, 3.0])
        velocity = mu * velocity + gradient
        theta = theta + lr * velocity
        np.testing.assert_allclose(np.asarray(state.mean), theta, rtol=1e-7)


def test_finite_difference_refuses_float32_with_a_tiny_epsilon():
    with jax.enable_x64(False):
        with pytest.raises(OptimizerError, match="need float64"):
            FiniteDifference().init(np.zeros(2, np.float32), 0)


def test_weight_decay_pulls_towards_zero():
    flat = landscapes.Landscape(name="flat", description="zero", dimension=2, start=(1.0, 1.0),
                                fitness_fn=lambda thetas, key: jnp.zeros(thetas.shape[:-1]))
    es = OpenES(sigma=0.1, population_size=4, learning_rate=0.1, weight_decay=0.5, shaping="none")
    state = es.init(jnp.array([1.0, -2.0]), 0)
    candidates, state = es.ask(state)
    new, _ = es.tell(state, candidates, flat.fitness(candidates))
    # SGD on -weight_decay * theta / sigma (the starter's l2coeff, in our 1/sigma units)
    np.testing.assert_allclose(np.asarray(new.mean), [1.0 - 0.1 * 0.5 * 1.0 / 0.1, -2.0 + 0.1 * 0.5 * 2.0 / 0.1])


def _starter_centered_ranks(x):
    """es_distributed/es.py's compute_centered_ranks, transcribed: ranks over every return of
    the batch, scaled to [-0.5, 0.5]."""
    ranks = np.empty(x.size, dtype=int)
    ranks[x.ravel().argsort()] = np.arange(x.size)
    return (ranks.reshape(x.shape).astype(np.float64) / (x.size - 1)) - 0.5


def test_weight_decay_is_the_openai_starters_l2coeff_under_adam():
    """Five iterations of OpenES (Adam 0.01, l2coeff 0.005, sigma 0.02, centered ranks) against a
    direct transcription of Salimans' starter on the same populations: g = sum over pairs of
    (rank+ - rank-) eps / P, then Adam on -g + l2coeff theta (es_distributed/es.py and
    optimizers.py). The starter's gradient is not divided by sigma; Adam does not see the
    difference, so the means must agree."""
    sigma, lr, l2 = 0.02, 0.01, 0.005
    es = OpenES(sigma=sigma, population_size=20, learning_rate=lr, update="adam", weight_decay=l2)
    theta = np.linspace(-1.0, 2.0, 7)
    state = es.init(jnp.asarray(theta), 3)
    m, v = np.zeros_like(theta), np.zeros_like(theta)
    target = np.arange(7.0)
    for t in range(1, 6):
        candidates, state = es.ask(state)
        candidates = np.asarray(candidates)
        returns = -np.sum((candidates - target) ** 2, axis=1)
        state, _ = es.tell(state, candidates, returns)
        # the starter, from the same noise: candidates theta +- sigma eps, pairs (i, i + P/2)
        eps = (candidates[:10] - theta) / sigma
        returns_n2 = np.stack([returns[:10], returns[10:]], axis=1)
        ranked = _starter_centered_ranks(returns_n2)
        g = (ranked[:, 0] - ranked[:, 1]) @ eps / returns_n2.size
        globalg = -g + l2 * theta
        a = lr * np.sqrt(1 - 0.999 ** t) / (1 - 0.9 ** t)
        m = 0.9 * m + 0.1 * globalg
        v = 0.999 * v + 0.001 * globalg * globalg
        theta = theta - a * m / (np.sqrt(v) + 1e-8)
        np.testing.assert_allclose(np.asarray(state.mean), theta, rtol=0, atol=1e-7)
    assert np.abs(theta - np.linspace(-1.0, 2.0, 7)).max() > 0.03  # they moved


def test_surrogate_gradient_is_refused_by_vanilla_algorithms():
    es = OpenES(population_size=4)
    with pytest.raises(OptimizerError, match="does not use a surrogate"):
        es.ask(es.init(jnp.zeros(2), 0), jnp.ones(2))


def test_config_holds_every_hyperparameter():
    es = OpenES(sigma=0.2, population_size=12, learning_rate=0.3, momentum=0.5)
    config = es.config()
    assert config["name"] == "openai-es"
    assert {f.name for f in dataclasses.fields(es)} <= set(config)


def test_dtype_choice_and_configs_keep_the_values_given():
    es = OpenES(population_size=10, learning_rate=0.01, shaping="none")
    record = optimizers.run_fused(es, DONUT, 5, sigma=[0.16], dtype="float32")[0]
    assert record.mean.dtype == np.float32 and record.optimizer["sigma"] == 0.16
    fd = optimizers.run_fused(FiniteDifference(), DONUT, 5, dtype="float32")[0]
    assert fd.mean.dtype == np.float64  # epsilon 1e-7 forces float64
    with pytest.raises(OptimizerError, match="dtype must be float32 or float64"):
        optimizers.run(es, DONUT, 5, dtype="int32")


def test_per_run_arguments_accept_ranges_and_arrays():
    es = OpenES(population_size=4)
    records = optimizers.run_fused(es, DONUT, 3, seeds=range(3), sigma=np.array([0.1, 0.2, 0.3]))
    assert [r.seed for r in records] == [0, 1, 2]
    assert [r.optimizer["sigma"] for r in records] == [0.1, 0.2, 0.3]


@pytest.mark.parametrize("fitness_shaping", sorted(shaping.SHAPINGS))
def test_a_run_is_bit_identical_alone_and_in_any_batch(fitness_shaping):
    """`sigmascope run --seed 3` and `--seeds 0-9` must give seed 3 the same record."""
    es = OpenES(population_size=20, learning_rate=0.002, update="adam", shaping=fitness_shaping)
    path = landscapes.get("narrowing-path")
    alone = optimizers.run_fused(es, path, 60, seeds=[3], sigma=[0.01], dtype="float32")[0]
    batch = optimizers.run_fused(
        es, [DONUT, path, path, DONUT, path], 60, seeds=[0, 1, 3, 3, 9],
        sigma=[0.1, 0.01, 0.01, 0.01, 0.2], dtype="float32",
    )
    for key, value in alone.arrays.items():
        if key != "wall_time":
            np.testing.assert_array_equal(value, batch[2].arrays[key], err_msg=key)


def test_flat_fitness_moves_nothing_under_any_shaping():
    """Tied fitness values share their rank: a plateau gives no gradient (no position bias)."""
    for name in shaping.SHAPINGS:
        es = OpenES(sigma=0.1, population_size=10, learning_rate=0.1, shaping=name)
        state = es.init(jnp.array([0.5, 0.0]), 0)
        for _ in range(5):
            candidates, state = es.ask(state)
            state, info = es.tell(state, candidates, jnp.zeros(10))
        np.testing.assert_array_equal(np.asarray(state.mean), [0.5, 0.0], err_msg=name)
    ties = jnp.array([1.0, 3.0, 3.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(shaping.centered_ranks(ties), (stats.rankdata(ties) - 1) / 5 - 0.5, atol=1e-12)


def test_momentum_with_adam_is_refused_per_run_too():
    es = OpenES(update="adam", population_size=4)
    with pytest.raises(OptimizerError, match="momentum applies to the sgd"):
        optimizers.run_fused(es, DONUT, 3, seeds=[0, 1], momentum=[0.0, 0.9])
    with pytest.raises(OptimizerError, match="momentum applies to the sgd"):
        optimizers.run(es, DONUT, 3, momentum=0.9)


def test_swept_small_epsilon_forces_float64():
    fd = FiniteDifference(epsilon=1e-3)
    record = optimizers.run_fused(fd, DONUT, 3, epsilon=[1e-7], dtype="float32", population_every=1)[0]
    assert record.mean.dtype == np.float64 and record.population.dtype == np.float64
    np.testing.assert_allclose(record.population[0, 0] - record.mean[0], [1e-7, 0.0], rtol=1e-6, atol=1e-15)


def test_a_run_can_stop_at_a_target_fitness():
    """stop_at ends the run at the first mean (after the start) that reaches the target: that
    mean is the final one, measured once, and the record holds the iterations before it."""
    landscape = landscapes.get("donut")
    full = run(OpenES(sigma=0.05, population_size=20, learning_rate=0.01), landscape, 200, seed=0)
    fitness = np.append(full.fitness, full.final_fitness)
    target = float(np.quantile(fitness, 0.5))
    first = 1 + int(np.argmax(fitness[1:] >= target))
    stopped = run(OpenES(sigma=0.05, population_size=20, learning_rate=0.01), landscape, 200, seed=0, stop_at=target)
    assert stopped.iterations == first and stopped.final_fitness >= target
    assert np.all(stopped.fitness[1:] < target)
    assert np.allclose(stopped.final_mean, full.mean_trajectory[first])
    assert stopped.run["stopped_early"] and stopped.optimizer["iterations"] == 200
    never = run(OpenES(sigma=0.05, population_size=20, learning_rate=0.01), landscape, 5, seed=0, stop_at=1e9)
    assert never.iterations == 5 and not never.run["stopped_early"]


def test_stop_patience_asks_for_several_iterations_in_a_row():
    landscape = landscapes.get("donut")
    full = run(OpenES(sigma=0.05, population_size=20, learning_rate=0.01), landscape, 200, seed=0)
    fitness = np.append(full.fitness, full.final_fitness)
    target = float(np.quantile(fitness, 0.5))
    above = fitness >= target
    third = next(t for t in range(3, len(fitness)) if t >= 3 and above[t - 2:t + 1].all())
    stopped = run(OpenES(sigma=0.05, population_size=20, learning_rate=0.01), landscape, 200, seed=0,
                  stop_at=target, stop_patience=3)
    assert stopped.iterations == third
    with pytest.raises(OptimizerError, match="stop_patience"):
        run(OpenES(sigma=0.05, population_size=20), landscape, 5, stop_at=0.0, stop_patience=0)
