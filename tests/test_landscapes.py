"""The landscape contract, the registry, and each Lehman landscape's defining property."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes
from sigmascope.landscapes import synthetic

LEHMAN = ["donut", "narrowing-path", "fleeting-peaks", "gradient-gap", "gradient-cliff"]


def f(name, points):
    return np.asarray(landscapes.get(name).fitness(jnp.asarray(points, dtype=jnp.float64)))


def test_registry_lists_the_five_with_tags():
    assert set(LEHMAN) <= set(landscapes.names())
    synthetic = set(landscapes.names("synthetic"))
    assert set(landscapes.names("paper:lehman2018")) & synthetic == set(LEHMAN)
    assert set(landscapes.names("paper:lehman2018")) - synthetic == {"humanoid", "humanoid-200"}  # section 4
    for name in LEHMAN:
        landscape = landscapes.get(name)
        assert {"synthetic", "paper:lehman2018"} <= landscape.tags
        assert landscape.dimension == 2 and len(landscape.box) == 2 and landscape.deterministic
        assert landscapes.describe(name)


def test_unknown_landscape_lists_valid_names():
    with pytest.raises(landscapes.UnknownNameError) as error:
        landscapes.get("donuts")
    assert "donut" in str(error.value) and "gradient-gap" in str(error.value)


@pytest.mark.parametrize("name", LEHMAN)
def test_batched_jit_vmap_and_float64(name):
    landscape = landscapes.get(name)
    points = jax.random.uniform(jax.random.key(0), (3, 4, 2), minval=-1, maxval=1, dtype=jnp.float64)
    values = landscape.fitness(points)
    assert values.shape == (3, 4) and values.dtype == jnp.float64
    jitted = jax.jit(landscape.fitness_fn)(points, None)
    mapped = jax.vmap(lambda p: landscape.fitness_fn(p, None))(points.reshape(12, 2))
    np.testing.assert_array_equal(np.asarray(jitted), np.asarray(values))
    np.testing.assert_allclose(np.asarray(mapped), np.asarray(values).reshape(12), rtol=0, atol=1e-15)
    assert np.all(np.asarray(values) >= 0)
    # The same formula evaluated by plain numpy agrees (the benchmark's reference loop uses it).
    np.testing.assert_allclose(synthetic.FORMULAS[name](np.asarray(points), np), values, rtol=1e-12)


@pytest.mark.parametrize("name", LEHMAN)
def test_wrong_shape_is_a_clear_error(name):
    with pytest.raises(landscapes.LandscapeError, match=r"shape \(\.\.\., 2\)"):
        landscapes.get(name).fitness(np.zeros((4, 3)))


def test_donut_has_a_zero_hole_around_its_peak():
    h = synthetic.DONUT_HOLE
    angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)

    def ring(r):
        return np.stack([r * np.cos(angles), r * np.sin(angles)], axis=-1)

    assert f("donut", [[0.0, 0.0]])[0] == 0.0  # the peak itself is in the hole
    for r in (0.0, 0.3 * h, 0.9 * h, 0.999 * h):
        assert np.all(f("donut", ring(r)) == 0.0)
    just_outside = f("donut", ring(1.001 * h))
    assert np.all(just_outside > 0.98)
    # Outside the hole fitness falls with the radius: the best points hug the hole's edge.
    radii = np.linspace(1.001 * h, 0.9, 200)
    along = f("donut", np.stack([radii, np.zeros_like(radii)], axis=-1))
    assert np.all(np.diff(along) < 0)


def test_narrowing_path_rises_and_narrows():
    xs = np.linspace(-0.8, 0.9, 9)
    on_path = f("narrowing-path", np.stack([xs, np.zeros_like(xs)], axis=-1))
    assert np.all(np.diff(on_path) > 0)  # fitness rises to the right along the path

    def half_width(x):
        ys = np.linspace(0, 0.5, 20001)
        values = f("narrowing-path", np.stack([np.full_like(ys, x), ys], axis=-1))
        return ys[np.argmax(values < values[0] / 2)]

    widths = [half_width(x) for x in xs]
    assert np.all(np.diff(widths) < 0)  # ... and the path narrows
    assert widths[-1] < 0.1 * widths[0]  # 17 times narrower at x = 0.9 than at -0.8


def test_fleeting_peaks_are_local_optima_on_a_rising_ramp():
    grad = jax.grad(lambda p: landscapes.get("fleeting-peaks").fitness(p))
    for x in synthetic.PEAK_POSITIONS:
        peak = f("fleeting-peaks", [[x, 0.0]])[0]
        around = f("fleeting-peaks", [[x - 0.06, 0.0], [x + 0.06, 0.0], [x, 0.06], [x, -0.06]])
        assert np.all(around < peak), x
        # Each is a true local maximum: the gradient vanishes near it and points back to it.
        assert float(grad(jnp.array([x + 0.01, 0.0]))[0]) < 0 < float(grad(jnp.array([x - 0.01, 0.0]))[0])
    # The ramp still leads right: the far side beats every peak.
    best_peak = max(f("fleeting-peaks", [[x, 0.0] for x in synthetic.PEAK_POSITIONS]))
    assert f("fleeting-peaks", [[0.9, 0.0]])[0] > best_peak


def test_gradient_gap_is_flat_zero_with_better_ground_beyond():
    lo, hi = synthetic.GAP
    xs = np.linspace(lo, hi, 101)
    ys = np.linspace(-0.5, 0.5, 11)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)
    assert np.all(f("gradient-gap", grid) == 0.0)
    grad = jax.grad(lambda p: landscapes.get("gradient-gap").fitness(p))
    assert np.all(np.asarray(grad(jnp.array([0.05, 0.1]))) == 0.0)  # no gradient to follow
    before, after = f("gradient-gap", [[lo - 1e-3, 0.0], [hi + 1e-3, 0.0]])
    assert 0 < before < after


def test_gradient_cliff_drops_to_zero_for_good():
    points = jax.random.uniform(jax.random.key(1), (2000, 2), minval=jnp.array([0.0, -1.0]),
                                maxval=jnp.array([1.2, 1.0]), dtype=jnp.float64)
    assert np.all(f("gradient-cliff", points) == 0.0)
    assert f("gradient-cliff", [[-1e-3, 0.0]])[0] > 0.49
    ramp_left = f("gradient-gap", [[-0.5, 0.2]])[0]
    assert f("gradient-cliff", [[-0.5, 0.2]])[0] == ramp_left  # same ramp before the edge


@pytest.mark.parametrize("name", LEHMAN)
def test_surrogate_is_the_formula_and_differentiable(name):
    landscape = landscapes.get(name)
    point = jnp.array([-0.5, 0.1])
    assert float(landscape.surrogate(point)) == float(landscape.fitness(point[None])[0])
    assert np.all(np.isfinite(np.asarray(jax.grad(landscape.surrogate)(point))))
