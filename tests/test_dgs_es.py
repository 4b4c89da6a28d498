"""DGS-ES: the Gauss-Hermite rule, the estimator's exactness, nonlocal search, rotations."""

import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import DGSES, OpenES
from sigmascope.optimizers.dgs_es import gauss_hermite


@pytest.mark.parametrize("order", [1, 2, 3, 5, 7, 9, 20])
def test_quadrature_matches_numpys_hermgauss(order):
    nodes, weights = gauss_hermite(order)
    reference_nodes, reference_weights = np.polynomial.hermite.hermgauss(order)
    np.testing.assert_allclose(nodes, reference_nodes, atol=1e-12)
    np.testing.assert_allclose(weights, reference_weights, rtol=1e-10, atol=1e-14)


def polynomial_landscape(coefficients):
    """f(theta) = sum_k c_k x^k + 0.3 y (linear in y), with exact smoothed derivatives."""
    def fitness(thetas, key=None):
        x, y = thetas[..., 0], thetas[..., 1]
        return sum(c * x**k for k, c in enumerate(coefficients)) + 0.3 * y
    return landscapes.Landscape(name="poly", description="test polynomial", dimension=2, start=(0.0, 0.0),
                                fitness_fn=fitness)


def smoothed_derivative(coefficients, x, sigma):
    """d/dx E[p(x + sigma v)], v ~ N(0, 1), from the Gaussian moments E[v^j]."""
    from math import comb

    def moment(j):
        return 0.0 if j % 2 else float(np.prod(np.arange(j - 1, 0, -2))) if j else 1.0

    derivative = np.polynomial.polynomial.polyder(coefficients)
    return sum(c * sum(comb(k, j) * x ** (k - j) * sigma**j * moment(j) for j in range(k + 1))
               for k, c in enumerate(derivative))


@pytest.mark.parametrize("order", [3, 5, 7])
def test_estimator_is_exact_when_its_integrand_has_degree_up_to_2m_minus_1(order):
    """The M-point rule integrates G(sqrt(2) sigma v) v exactly while that has degree <= 2M - 1,
    i.e. for a fitness polynomial of degree <= 2M - 2 along the direction."""
    sigma, x = 0.8, 0.4
    rng = np.random.default_rng(order)
    exact_degree = 2 * order - 2
    coefficients = rng.normal(size=exact_degree + 1)
    dgs = DGSES(order=order, radius=sigma, learning_rate=1.0, update="sgd", gamma=0.0)
    landscape = polynomial_landscape(coefficients)
    state = dgs.init(jnp.array([x, 0.0]), 0)
    candidates, state = dgs.ask(state)
    assert candidates.shape == (2 * order, 2)
    new, _ = dgs.tell(state, candidates, landscape.fitness(candidates))
    estimate = np.asarray(new.mean - state.mean)
    assert estimate[0] == pytest.approx(smoothed_derivative(coefficients, x, sigma), rel=1e-9)
    assert estimate[1] == pytest.approx(0.3, rel=1e-9)
    # One degree more and the rule is no longer exact.
    higher = np.append(coefficients, 1.0)
    state = dgs.init(jnp.array([x, 0.0]), 0)
    candidates, state = dgs.ask(state)
    new, _ = dgs.tell(state, candidates, polynomial_landscape(higher).fitness(candidates))
    assert float(new.mean[0] - state.mean[0]) != pytest.approx(smoothed_derivative(higher, x, sigma), rel=1e-6)


PEAK = np.array([2.0, 0.5])


def flat_with_a_peak():
    """Exactly zero except a bump (1 - d^2 / 1.2^2)^2 within 1.2 of (2, 0.5); start 2.06 away."""
    def fitness(thetas, key=None):
        d2 = (thetas[..., 0] - PEAK[0]) ** 2 + (thetas[..., 1] - PEAK[1]) ** 2
        return jnp.maximum(1 - d2 / 1.2**2, 0.0) ** 2
    return landscapes.Landscape(name="needle", description="flat almost everywhere", dimension=2, start=(0.0, 0.0),
                                fitness_fn=fitness)


def test_large_radius_finds_a_peak_where_small_sigma_es_does_not_move():
    needle = flat_with_a_peak()
    assert float(needle.fitness(jnp.zeros((1, 2)))[0]) == 0.0
    dgs = optimizers.run(DGSES(), needle, 300, seed=0)
    assert np.linalg.norm(dgs.final_mean - PEAK) < 0.1 and dgs.final_fitness > 0.95
    es = optimizers.run(OpenES(sigma=0.01, population_size=20, learning_rate=0.1, update="adam"), needle, 300, seed=0)
    np.testing.assert_array_equal(es.final_mean, [0.0, 0.0])  # flat: no rank, no step
    assert es.final_fitness == 0.0


def test_a_stalled_gradient_rotates_the_directions_and_redraws_the_radii():
    dgs = DGSES(radius=1.0, beta=0.2, gamma=0.5)
    flat = landscapes.Landscape(name="flat", description="zero", dimension=3, start=(0.0,) * 3,
                                fitness_fn=lambda thetas, key: jnp.zeros(thetas.shape[:-1]))
    state = dgs.init(jnp.zeros(3), 0)
    candidates, state = dgs.ask(state)
    np.testing.assert_array_equal(np.asarray(state.memory.directions), np.eye(3))
    new, info = dgs.tell(state, candidates, flat.fitness(candidates))
    directions, radii = (np.asarray(a) for a in new.memory)
    assert not np.allclose(directions, np.eye(3))
    np.testing.assert_allclose(directions @ directions.T, np.eye(3), atol=1e-12)
    assert np.all((radii > 0.8) & (radii < 1.2)) and len(set(radii.tolist())) == 3


def test_bad_hyperparameters():
    with pytest.raises(optimizers.OptimizerError, match="radius - beta must be > 0"):
        DGSES(radius=0.1, beta=0.2)
    with pytest.raises(optimizers.OptimizerError, match="order"):
        DGSES(order=0)
