"""Guided-ES, its surrogate buffer, the least-squares demo, and the Maheswaranathan 2019 result."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from sigmascope import landscapes, optimizers
from sigmascope.landscapes import least_squares
from sigmascope.optimizers import GuidedES, RunRecord
from sigmascope.recipes import maheswaranathan2019


def perturbations(optimizer, state, gradient):
    candidates, state = optimizer.ask(state, gradient)
    half = optimizer.population_size // 2
    return np.asarray(candidates[:half] - state.mean), state


def test_perturbation_covariance_is_the_papers():
    n, k, sigma, alpha = 6, 2, 0.3, 0.4
    ges = GuidedES(sigma=sigma, alpha=alpha, subspace=k, population_size=400_000)
    state = ges.init(jnp.zeros(n), 0)
    g1, g2 = np.eye(n)[0] + np.eye(n)[1], np.eye(n)[2] * 3.0
    _, state = ges.ask(state, jnp.asarray(g1))
    eps, state = perturbations(ges, state, jnp.asarray(g2))
    basis, _ = np.linalg.qr(np.stack([g2, g1], axis=1))
    expected = sigma**2 * (alpha / n * np.eye(n) + (1 - alpha) / k * basis @ basis.T)
    np.testing.assert_allclose(np.cov(eps.T), expected, atol=4e-3 * sigma**2)
    assert np.trace(expected) == pytest.approx(sigma**2)  # sigma is the overall length


def test_before_any_gradient_and_after_a_bad_one_the_search_is_isotropic():
    n, sigma = 4, 0.2
    ges = GuidedES(sigma=sigma, alpha=0.1, subspace=3, population_size=200_000)
    state = ges.init(jnp.zeros(n), 1)
    eps, state = perturbations(ges, state, jnp.ones(n))
    assert int(state.memory.count) == 1
    for bad in (jnp.full(n, jnp.nan), jnp.zeros(n), jnp.array([1.0, jnp.inf, 0.0, 0.0])):
        eps, reset = perturbations(ges, state, bad)
        assert int(reset.memory.count) == 0  # the buffer is emptied, as the reference does
        np.testing.assert_allclose(np.cov(eps.T), sigma**2 / n * np.eye(n), atol=3e-4)


def test_buffer_keeps_the_last_k_and_skips_dependent_directions():
    ges = GuidedES(subspace=2, population_size=2)
    state = ges.init(jnp.zeros(3), 0)
    for g in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]):
        _, state = ges.ask(state, jnp.asarray(g))
    np.testing.assert_array_equal(np.asarray(state.memory.gradients), [[0, 0, 1.0], [0, 1.0, 0]])
    _, state = ges.ask(state, jnp.asarray([0, 0, 2.0]))  # parallel to the newest one
    basis, rank = ges.basis(state.memory)
    assert int(rank) == 1 and np.all(np.asarray(basis)[:, 1] == 0)


def test_estimate_is_unbiased_for_the_projected_gradient_on_a_linear_function():
    """For f(x) = w.x, E[g] = beta * Sigma w: with alpha = 1 that is beta w / n."""
    n, w = 5, jnp.array([1.0, -2.0, 0.5, 0.0, 3.0])
    ges = GuidedES(sigma=0.1, alpha=1.0, beta=2.0, population_size=400_000, learning_rate=1.0)
    state = ges.init(jnp.zeros(n), 3)
    candidates, state = ges.ask(state, w)
    new, _ = ges.tell(state, candidates, candidates @ w)
    np.testing.assert_allclose(np.asarray(new.mean), 2.0 * np.asarray(w) / n, atol=0.01)


@pytest.mark.parametrize("make, message", [
    (lambda: GuidedES(alpha=1.5), "alpha must lie in"),
    (lambda: GuidedES(sigma=0.0), "sigma"),
    (lambda: GuidedES(beta=-1.0), "beta"),
    (lambda: GuidedES(subspace=0), "subspace"),
    (lambda: GuidedES(population_size=3), "even integer"),
])
def test_bad_hyperparameters(make, message):
    with pytest.raises(optimizers.OptimizerError, match=message):
        make()


def test_ask_needs_a_surrogate_of_the_right_shape():
    ges = GuidedES()
    state = ges.init(jnp.zeros(3), 0)
    with pytest.raises(optimizers.OptimizerError, match="needs a surrogate gradient"):
        ges.ask(state)
    with pytest.raises(optimizers.OptimizerError, match="must have shape"):
        ges.ask(state, jnp.ones(4))


def test_least_squares_problem_matches_scipy():
    a, b, bias, solution, best_loss = least_squares.problem()
    assert a.shape == (2000, 1000) and abs(np.linalg.norm(bias) - 1) < 1e-12
    reference = scipy.linalg.lstsq(a, b)[0]
    np.testing.assert_allclose(solution, reference, atol=1e-8)
    problem = landscapes.get("least-squares")
    assert problem.constants["optimum_fitness"] == pytest.approx(-best_loss)
    at_optimum = float(problem.fitness(jnp.asarray(solution)[None])[0])
    assert at_optimum == pytest.approx(-best_loss, rel=1e-10)
    assert float(problem.fitness(jnp.zeros((1, 1000)))[0]) < at_optimum


def test_least_squares_surrogate_is_biased_noisy_and_has_the_true_part():
    problem = landscapes.get("least-squares")
    theta = jnp.asarray(np.random.default_rng(0).normal(size=1000) * 0.1)
    true = np.asarray(jax.grad(lambda x: problem.fitness(x[None])[0])(theta))
    one, two = (np.asarray(problem.surrogate_gradient(theta, jax.random.key(s))) for s in (0, 1))
    cosine = one @ true / np.linalg.norm(one) / np.linalg.norm(true)
    # e + (bias + 1.5 noise)|e| with unit, nearly orthogonal bias and noise: cos about 1/sqrt(4.25).
    assert 0.35 < cosine < 0.6
    assert not np.allclose(one, two)  # fresh noise on every call
    noiseless = least_squares.make(noise_scale=0.0)
    np.testing.assert_allclose(
        np.asarray(noiseless.surrogate_gradient(theta, jax.random.key(0)))
        + np.linalg.norm(true) * least_squares.problem()[2],
        true, rtol=1e-6, atol=1e-9,
    )


@pytest.mark.slow
def test_maheswaranathan2019_ordering_guided_below_es_below_surrogate_descent(tmp_path, capsys):
    """The paper's Figure 1 result with the recipe's settings: 10,000 iterations, one seed, by
    ``reproduce maheswaranathan2019`` end to end (the suite's one run of the recipe): its
    records, figure and summary."""
    import json

    from sigmascope import cli

    out = tmp_path / "ges"
    assert cli.main(["reproduce", "maheswaranathan2019", "--out", str(out), "--seeds", "0"]) == 0
    capsys.readouterr()
    assert (out / "fig1-least-squares.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "summary.json").read_text())
    assert [row["label"] for row in summary["configurations"]][0] == "Guided-ES"
    records = {r.run["slug"]: r for r in map(RunRecord.load, sorted(out.rglob("*.run.npz")))}
    assert sorted(records) == ["guided-es", "surrogate-descent", "vanilla-es"]
    final = {slug: maheswaranathan2019.gap(r)[-1] for slug, r in records.items()}
    assert final["guided-es"] < final["vanilla-es"] < final["surrogate-descent"]
    # Sizes as the reference notebooks give them: GD on the surrogate plateaus near 0.06,
    # Guided-ES ends near 0.004-0.012.
    assert 0.04 < final["surrogate-descent"] < 0.09
    assert final["guided-es"] < 0.012
    gd = maheswaranathan2019.gap(records["surrogate-descent"])
    assert abs(gd[2000] - gd[-1]) < 0.015  # a plateau, not slow progress


@pytest.mark.parametrize("slug, alpha, beta", [("vanilla-es", 1.0, 1.0), ("guided-es", 0.5, 2.0)])
def test_the_demos_methods_take_the_reference_notebooks_steps(slug, alpha, beta):
    """One step of the recipe's ES methods against the reference notebooks' update, transcribed
    (the JAX notebook's vanilla ES and the TF1 notebook's Guided-ES): x <- x - lr * beta /
    (2 sigma^2) * (f(x + eps) - f(x - eps)) * eps, f the loss, from the same perturbation eps."""
    method = next(m for m in maheswaranathan2019.configurations() if m.slug == slug)
    es = method.optimizer()
    assert (es.alpha, es.beta, es.sigma, es.learning_rate) == (alpha, beta, 0.1, 0.2)
    task = landscapes.get("least-squares")
    state = es.init(jnp.zeros(task.dimension, jnp.float32), 0)
    gradient = task.surrogate_gradient(state.mean, jax.random.key(1))
    candidates, state = es.ask(state, gradient)
    fitness = task.fitness(candidates)
    new, _ = es.tell(state, candidates, fitness)
    eps = np.asarray(candidates[0] - state.mean, np.float64)
    loss_pos, loss_neg = -np.asarray(fitness, np.float64)
    expected = 0.0 - 0.2 * beta / (2 * 0.1**2) * (loss_pos - loss_neg) * eps
    np.testing.assert_allclose(np.asarray(new.mean), expected, rtol=2e-4, atol=1e-7)
