"""The mass-spring robot (Kurenkov & Maksudov 2021, section 3.2; DiffTaichi's robot B): its
geometry, what its physics conserves, its gradients, its two contact treatments."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes
from sigmascope.landscapes import massspring as ms

ROBOT = ms.robot_b()
CONTROLLER = ms.Controller.for_robot(ROBOT)


def test_robot_b_has_the_papers_masses_springs_and_parameters():
    assert (ROBOT.masses, ROBOT.spring_count) == (14, 30)
    assert np.count_nonzero(ROBOT.actuation) == 4 and set(ROBOT.actuation) == {0.0, 0.15}
    assert np.all(ROBOT.stiffness == 3e4)
    assert ROBOT.positions[ms.HEAD].tolist() == pytest.approx([0.225, 0.125])
    assert len({frozenset(pair) for pair in ROBOT.springs.tolist()}) == 30  # no spring twice
    ends = ROBOT.positions[ROBOT.springs[:, 0]] - ROBOT.positions[ROBOT.springs[:, 1]]
    np.testing.assert_allclose(np.linalg.norm(ends, axis=1), ROBOT.rest_lengths)  # at rest at the start
    assert ROBOT.positions[:, 1].min() > 0.1  # it starts above the ground and falls onto it
    # 10 sines + 4 x 14 per-mass inputs + 2 goal inputs -> 32 -> 30: "about 3.2k parameters"
    assert (CONTROLLER.inputs, CONTROLLER.size) == (68, 3198)
    assert CONTROLLER.layers == [32 * 68 + 32, 30 * 32 + 30]


def test_the_controller_initialization_is_difftaichis():
    theta = np.stack([CONTROLLER.initial(seed) for seed in range(20)])
    w1, b1, w2, b2 = CONTROLLER.unpack(theta)
    assert np.all(b1 == 0) and np.all(b2 == 0)
    assert w1.std() == pytest.approx(2 * np.sqrt(2 / (32 + 68)), rel=0.02)
    assert w2.std() == pytest.approx(3 * np.sqrt(2 / (32 + 30)), rel=0.03)
    assert not np.array_equal(theta[0], theta[1])


def _fall(constants, steps, height=1.0, theta=None):
    theta = jnp.zeros(CONTROLLER.size) if theta is None else jnp.asarray(theta)
    return ms.simulate(theta, "naive", ROBOT.lifted(height), dataclasses.replace(constants, steps=steps), record=True)


def test_a_short_free_fall_matches_the_analytic_one():
    """No damping, no actuation (a zero controller outputs tanh(0) = 0), springs at rest length,
    lifted 1 unit so no mass reaches the ground in 100 steps (0.4 s): every mass falls as
    semi-implicit Euler's y_n = y_0 + g dt^2 n (n + 1) / 2, within O(dt) of y_0 + g t^2 / 2."""
    c = ms.Constants(damping=0.0, length_epsilon=0.0)
    steps = 100
    trace = _fall(c, steps)
    n = np.arange(steps + 1)
    start = ROBOT.lifted(1.0).positions
    discrete = start[None, :, 1] + c.gravity * c.dt**2 * (n * (n + 1) / 2)[:, None]
    np.testing.assert_allclose(np.asarray(trace["positions"])[:, :, 1], discrete, atol=1e-12)
    np.testing.assert_allclose(np.asarray(trace["positions"])[:, :, 0], np.broadcast_to(start[:, 0], (steps + 1, 14)),
                               atol=1e-12)
    t = n * c.dt
    continuous = start[None, :, 1] + 0.5 * c.gravity * t[:, None] ** 2
    gap = np.abs(np.asarray(trace["positions"])[:, :, 1] - continuous)
    assert gap.max() <= 0.5 * abs(c.gravity) * c.dt * t.max() + 1e-12  # Euler's first-order error
    assert gap.max() > 0  # and it is Euler, not the exact parabola
    np.testing.assert_allclose(np.asarray(trace["velocities"])[-1, :, 1], c.gravity * t[-1], rtol=1e-12)


def test_internal_forces_conserve_momentum_whatever_the_controller_does():
    """Springs push their two ends equally and oppositely: with no gravity, damping or ground
    contact the centre of the masses stays put while an acting controller deforms the robot."""
    c = ms.Constants(gravity=0.0, damping=0.0)
    trace = _fall(c, 300, theta=CONTROLLER.initial(seed=3) * 3)
    positions = np.asarray(trace["positions"])
    np.testing.assert_allclose(positions.mean(axis=1), np.broadcast_to(positions[0].mean(axis=0), (301, 2)), atol=1e-12)
    np.testing.assert_allclose(np.asarray(trace["velocities"]).sum(axis=1), 0.0, atol=1e-10)
    shape_change = np.abs(positions - positions.mean(axis=1, keepdims=True)
                          - (positions[0] - positions[0].mean(axis=0)))
    assert shape_change.max() > 1e-3  # the springs did act


@pytest.mark.parametrize("collision", ms.COLLISIONS)
def test_the_jax_program_is_the_plain_numpy_simulator(collision):
    thetas = np.stack([CONTROLLER.initial(seed) for seed in range(3)])
    expected = ms.simulate_numpy(thetas, collision)
    got = np.asarray(jax.vmap(lambda t: ms.simulate(t, collision))(jnp.asarray(thetas)))
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_gradients_agree_with_finite_differences_in_flight():
    """Before any contact the dynamics are smooth: jax.grad of the head's distance (through 150
    steps of springs, sines and tanh) matches central differences along random directions."""
    c = ms.Constants(steps=150)
    robot = ROBOT.lifted(0.5)

    def walked(theta):
        return ms.distance(theta, "naive", robot, c)

    theta = jnp.asarray(CONTROLLER.initial(seed=1))
    gradient = np.asarray(jax.grad(walked)(theta))
    assert np.linalg.norm(gradient) > 1e-3
    rng = np.random.default_rng(0)
    for _ in range(3):
        direction = rng.standard_normal(CONTROLLER.size)
        direction /= np.linalg.norm(direction)
        eps = 1e-5
        central = (walked(theta + eps * direction) - walked(theta - eps * direction)) / (2 * eps)
        assert float(central) == pytest.approx(float(gradient @ direction), rel=1e-5, abs=1e-9)


def test_naive_contact_lets_masses_sink_and_the_fix_stops_them_at_the_ground():
    thetas = np.stack([CONTROLLER.initial(seed) for seed in range(4)])
    lowest = {}
    for collision in ms.COLLISIONS:
        trace = jax.vmap(lambda t, collision=collision: ms.simulate(t, collision, record=True))(jnp.asarray(thetas))
        lowest[collision] = float(np.asarray(trace["positions"])[..., 1].min())
    ground = ms.Constants().ground
    assert lowest["naive"] < ground - 5e-4  # it zeroes velocities only once a mass is below
    assert lowest["toi"] >= ground - 1e-6  # a sinking mass stops where it meets the ground


def test_with_contact_the_fitness_jumps_where_the_naive_gradient_sees_a_gentle_slope():
    """The naive gradient is the exact derivative of a program whose result jumps whenever a
    contact comes or goes: a step of 1e-4 to 1e-2 along it changes the distance at a rate far
    from the slope it promises (in the flight test above the two agree to 1e-5)."""
    task = landscapes.get("massspring")
    theta = jnp.asarray(CONTROLLER.initial(seed=0))
    gradient = np.asarray(task.surrogate_gradient(theta))
    slope = np.linalg.norm(gradient)
    steps = np.array([1e-4, 1e-3, 1e-2])
    ahead = np.asarray(task.fitness(theta[None] + jnp.asarray(steps[:, None] * gradient / slope)))
    rates = (ahead - float(task.fitness(theta[None])[0])) / steps
    assert np.max(np.abs(rates - slope)) > 10 * slope, (slope, rates)


def test_the_landscapes_are_registered_batched_and_recorded():
    assert {"massspring", "massspring-toi"} <= set(landscapes.names("paper:kurenkov2021"))
    for name, collision in (("massspring", "naive"), ("massspring-toi", "toi")):
        task = landscapes.get(name)
        assert task.dimension == 3198 and task.pure_jax and task.has_surrogate
        assert task.constants["collision"] == collision
        np.testing.assert_array_equal(task.start, CONTROLLER.initial(seed=0))
        thetas = np.stack([CONTROLLER.initial(seed) for seed in range(6)]).reshape(2, 3, -1)
        values = np.asarray(task.fitness(thetas))
        assert values.shape == (2, 3)
        expected = ms.simulate_numpy(thetas.reshape(6, -1), collision)[:, ms.HEAD, 0] - 0.225
        np.testing.assert_allclose(values.ravel(), expected, atol=1e-9)
        json.dumps(task.config())  # what a run record stores
    with pytest.raises(landscapes.LandscapeError, match="collision must be one of naive, toi"):
        ms.make("soft")


def test_a_population_larger_than_a_chunk_gets_every_fitness_in_order():
    task = landscapes.get("massspring")
    count = ms.BATCH_CHUNK + 2  # one full chunk and a padded one
    thetas = np.stack([CONTROLLER.initial(seed) for seed in range(count)])
    expected = ms.simulate_numpy(thetas, "naive")[:, ms.HEAD, 0] - 0.225
    np.testing.assert_allclose(np.asarray(task.fitness(thetas)), expected, atol=1e-9)
