"""Policies, observation normalization, and the MuJoCo pendulum with its JAX twin, checked
against closed forms (a physical pendulum's period, the energy of hanging at rest), against
each other, and against finite differences."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes
from sigmascope.landscapes.mujoco import ObservationNormalizer, Policy, PolicyError, pendulum
from sigmascope.landscapes.mujoco.policy import normalize

POLICY = Policy.mlp(8, (64, 64), 1)
NO_COULOMB = dataclasses.replace(pendulum.RigParameters(), coulomb_friction=0.0)


def moving_policies(count, seed=0):
    """Policies whose output matters from the first step (the initial output layer is tiny)."""
    thetas = np.stack([POLICY.initial(seed=seed + k) for k in range(count)])
    thetas[:, -65:] *= 100
    return thetas


def test_policy_layout_and_size():
    assert POLICY.size == 4801  # Kurenkov & Maksudov's 8 -> 64 -> 64 -> 1
    assert POLICY.layers == [8 * 64 + 64, 64 * 64 + 64, 64 + 1] and sum(POLICY.layers) == POLICY.size
    linear = Policy.linear(3, 2)
    theta = np.arange(8.0)  # W = [[0, 1, 2], [3, 4, 5]], b = [6, 7]
    assert np.allclose(linear.act(linear.unpack(theta[None]), np.array([[1.0, 10.0, 100.0]])), [[216.0, 550.0]])
    with pytest.raises(PolicyError, match="4801 parameters"):
        POLICY.check(np.zeros(4800))


def test_numpy_and_jax_policies_agree_row_by_row():
    thetas = moving_policies(5)
    observations = np.random.default_rng(1).normal(size=(5, 8))
    batch = POLICY.act(POLICY.unpack(thetas), observations)
    for theta, observation, action in zip(thetas, observations, batch):
        assert np.allclose(POLICY.act_jax(jnp.asarray(theta), jnp.asarray(observation)), action, atol=1e-12)
        # one policy alone gives the same bits as inside a batch
        assert np.array_equal(POLICY.act(POLICY.unpack(theta[None]), observation[None])[0], action)


def test_discretized_actions_take_only_their_levels():
    policy = Policy.mlp(4, (8,), 2, bins=5, action_low=-0.4, action_high=0.4)
    thetas = np.random.default_rng(0).normal(size=(50, policy.size))
    actions = policy.act(policy.unpack(thetas), np.random.default_rng(1).normal(size=(50, 4)))
    assert set(np.round(actions.ravel(), 12)) <= set(np.round(np.linspace(-0.4, 0.4, 5), 12))


def test_observation_normalizer_follows_salimans():
    normalizer = ObservationNormalizer(3)
    assert np.allclose(normalizer.std, 1.0)  # the pseudo-count start: mean 0, std 1
    data = np.random.default_rng(0).normal([1.0, -2.0, 0.0], [3.0, 0.5, 0.001], size=(4000, 3))
    normalizer.include(data[:1000])
    normalizer.include(data[1000:])
    count = 4000 + 1e-2
    mean = data.sum(axis=0) / count
    variance = (1e-2 + (data**2).sum(axis=0)) / count - mean**2
    assert np.allclose(normalizer.mean, mean) and np.allclose(normalizer.std, np.sqrt(np.maximum(variance, 1e-2)))
    assert normalizer.std[2] == pytest.approx(0.1)  # the variance floor 1e-2
    again = ObservationNormalizer.from_state(normalizer.state())
    assert np.allclose(again.mean, normalizer.mean) and np.allclose(again.std, normalizer.std)
    mean, std = normalizer.frozen()
    assert np.abs(normalize(np.array([[1e6, -1e6, 0.0]]), mean, std)).max() == 5.0


def test_the_rig_model_has_the_period_of_its_physical_pendulum():
    import mujoco

    rig = dataclasses.replace(pendulum.RigParameters(), viscous_friction=0.0, coulomb_friction=0.0, dt=0.0005)
    model = mujoco.MjModel.from_xml_string(pendulum.mjcf(rig))
    data = mujoco.MjData(model)
    data.qpos[0] = 0.02  # small amplitude: T = 2 pi sqrt(J / (m g l))
    angles = []
    for _ in range(int(3.0 / rig.dt)):
        mujoco.mj_step(model, data)
        angles.append(data.qpos[0])
    angles = np.array(angles)
    crossings = np.flatnonzero((angles[:-1] > 0) & (angles[1:] <= 0)) * rig.dt
    assert np.mean(np.diff(crossings)) == pytest.approx(2 * np.pi * np.sqrt(rig.inertia / rig.mgl), rel=2e-3)


def test_hanging_at_rest_costs_the_papers_initial_cost():
    task = pendulum.PendulumRig(policy=POLICY)
    result = task.episodes(np.zeros((1, POLICY.size)))
    assert result["cost"][0] == pytest.approx(500 * (0.125 * 9.8 * 0.155) ** 2, rel=1e-9)  # 18.03, the paper's ~17.9
    assert not result["unstable"][0]


def test_mujoco_and_the_jax_twin_agree_with_the_same_parameters():
    thetas = moving_policies(4)
    costs = pendulum.PendulumRig(NO_COULOMB, POLICY).episodes(thetas)["cost"]
    twin = [float(pendulum.surrogate_cost(jnp.asarray(theta), POLICY, NO_COULOMB)) for theta in thetas]
    assert len(set(np.round(costs, 3))) == 4  # the policies do different things
    np.testing.assert_allclose(costs, twin, rtol=0.01)  # MuJoCo's implicit damping is the only difference


def test_surrogate_gradient_matches_finite_differences():
    theta = jnp.asarray(moving_policies(1, seed=3)[0])
    gradient = jax.grad(pendulum.surrogate_cost)(theta, POLICY, NO_COULOMB)
    direction = jax.random.normal(jax.random.key(0), theta.shape)
    direction = direction / jnp.linalg.norm(direction)
    h = 1e-5
    numeric = (pendulum.surrogate_cost(theta + h * direction, POLICY, NO_COULOMB)
               - pendulum.surrogate_cost(theta - h * direction, POLICY, NO_COULOMB)) / (2 * h)
    assert float(gradient @ direction) == pytest.approx(float(numeric), rel=1e-4)


def test_the_registered_task_and_its_two_surrogates():
    task = landscapes.get("pendulum-swingup")
    assert task.dimension == 4801 and not task.pure_jax and "mujoco" in task.tags
    assert task.fitness(np.asarray(task.start)[None])[0] == pytest.approx(-18.03, abs=0.05)
    theta = jnp.asarray(moving_policies(1, seed=5)[0])
    raw = np.asarray(task.surrogate_gradient(theta))
    steps = np.asarray(landscapes.get("pendulum-swingup-steps").surrogate_gradient(theta))
    assert np.all(np.isfinite(raw)) and np.linalg.norm(raw) > 0
    cosine = raw @ steps / np.linalg.norm(raw) / np.linalg.norm(steps)
    assert cosine > 0.3  # Adam steps on the same cost go the same way as its gradient
    # The twin's default torque constant is off: its gradient is a surrogate, not the truth.
    assert task.constants["simulator"]["torque_constant"] != task.constants["rig"]["torque_constant"]


def test_unstable_or_broken_policies_get_the_worst_fitness_not_nan():
    task = pendulum.PendulumRig(policy=POLICY)
    thetas = moving_policies(3)
    thetas[1, 7] = np.nan
    thetas[2, -1] = np.inf
    result = task.episodes(thetas)
    assert list(result["unstable"]) == [False, True, True]
    assert np.all(np.isfinite(result["cost"])) and np.all(result["cost"][1:] == -pendulum.WORST_FITNESS)
    assert pendulum.WORST_FITNESS < -18.03
    with pytest.raises(PolicyError, match="4801"):
        task.episodes(np.zeros((2, 10)))


def test_delay_and_sensor_noise():
    thetas = moving_policies(1)
    plain = pendulum.PendulumRig(NO_COULOMB, POLICY).episodes(thetas, record=True)
    late = pendulum.PendulumRig(dataclasses.replace(NO_COULOMB, delay=3), POLICY).episodes(thetas, record=True)
    assert np.all(late["current"][0, :3] == 0)  # nothing arrives during the first three steps
    assert late["cost"][0] != plain["cost"][0]
    noisy = dataclasses.replace(NO_COULOMB, sensor_noise=0.01)
    task = pendulum.PendulumRig(noisy, POLICY)
    a, b, c = (task.episodes(thetas, seeds=[s])["cost"][0] for s in (0, 0, 1))
    assert a == b != c
    landscape = pendulum.make(rig=noisy)
    assert not landscape.deterministic


def test_float32_policy_arithmetic_changes_costs_only_in_the_last_digits():
    thetas = moving_policies(6)
    single = Policy.mlp(8, (64, 64), 1, dtype="float32")
    costs64 = pendulum.PendulumRig(NO_COULOMB, POLICY).episodes(thetas)["cost"]
    costs32 = pendulum.PendulumRig(NO_COULOMB, single).episodes(thetas)["cost"]
    np.testing.assert_allclose(costs32, costs64, rtol=1e-4)
    assert single.act(single.unpack(thetas), np.ones((6, 8))).dtype == np.float32


def test_squashed_policies_are_tanh_of_the_linear_output_in_numpy_and_jax():
    import jax.numpy as jnp

    plain, squashed = Policy.mlp(8, (16,), 1), Policy.mlp(8, (16,), 1, squash=True)
    rng = np.random.default_rng(0)
    thetas, observations = 3 * rng.standard_normal((4, plain.size)), rng.standard_normal((4, 8))
    linear = plain.act(plain.unpack(thetas), observations)
    assert np.allclose(squashed.act(squashed.unpack(thetas), observations), np.tanh(linear))
    assert np.allclose(squashed.act_jax(jnp.asarray(thetas[1]), jnp.asarray(observations[1])), np.tanh(linear[1]),
                       atol=1e-6)
    with pytest.raises(PolicyError):
        Policy.mlp(8, (16,), 1, squash=True, bins=3)


def test_initial_hidden_biases_are_drawn_only_when_asked():
    policy = Policy.mlp(8, (64, 64), 1)
    zero, drawn = policy.initial(seed=1), policy.initial(seed=1, hidden_bias=1.0)
    layout = np.cumsum([0] + policy.layers)
    first_bias = slice(layout[0] + 8 * 64, layout[1])
    output_bias = slice(layout[3] - 1, layout[3])
    assert not zero[first_bias].any() and 0.7 < drawn[first_bias].std() < 1.3
    assert not drawn[output_bias].any()


def test_the_energy_pumping_controller_sets_the_floor_of_the_cost():
    """Its cost on the MuJoCo rig equals a plain semi-implicit Euler simulation of the same
    controller (written here, independently of the MJCF) to a few percent, and no policy near
    the start does better."""
    rig = pendulum.RigParameters(coulomb_friction=0.0)
    angle = velocity = cost = 0.0
    for _ in range(rig.steps):
        energy = 0.5 * rig.inertia * velocity**2 - rig.mgl * np.cos(angle)
        current = -np.sign(energy * (velocity or 1.0))
        acceleration = (rig.torque_constant * current - rig.mgl * np.sin(angle) - rig.viscous_friction * velocity)
        velocity += rig.dt * acceleration / rig.inertia
        angle += rig.dt * velocity
        cost += (0.5 * rig.inertia * velocity**2 - rig.mgl * np.cos(angle)) ** 2
    floor = pendulum.energy_pumping_cost(rig)
    assert floor == pytest.approx(cost, rel=0.05)
    assert 1.5 < pendulum.energy_pumping_cost() < 2.5  # 1.9 J^2 with the bearing's Coulomb friction
    task = pendulum.PendulumRig()
    thetas = np.stack([task.policy.initial(seed=s, output_scale=1.0) for s in range(8)])
    assert task.episodes(thetas)["cost"].min() > floor


def test_a_recorded_episode_has_what_viewers_draw():
    """Angles, actions and rewards per step, and the arm's pose as MuJoCo places it: its centre
    of mass l from the axis, straight down at angle 0 and to the side at a quarter turn."""
    thetas = moving_policies(2)
    rig = pendulum.PendulumRig(NO_COULOMB, POLICY)
    trace = rig.episodes(thetas, record=True)
    steps = NO_COULOMB.steps
    assert trace["angle"].shape == trace["current"].shape == trace["reward"].shape == (2, steps)
    assert np.allclose(-trace["reward"].sum(axis=1), trace["cost"])
    assert trace["xpos"].shape == (steps, 2, 3) and trace["xquat"].shape == (steps, 2, 4)
    import mujoco

    poses = rig.body_poses([0.0, np.pi / 2])
    arm = rig.model.body("arm").id
    centre_in_arm = rig.model.body_ipos[arm]  # the centre of mass in the arm's frame
    for angle, quaternion in zip([0.0, np.pi / 2], poses["xquat"][:, arm]):
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, quaternion)
        centre = rotation.reshape(3, 3) @ centre_in_arm
        assert np.linalg.norm(centre) == pytest.approx(NO_COULOMB.length)
        assert centre[2] == pytest.approx(-NO_COULOMB.length * np.cos(angle), abs=1e-9)


def test_algorithm_2s_simulator_steps_take_the_runs_own_rule():
    """Kurenkov & Maksudov's compute_difsim_gradient steps the simulator with the run's own update
    rule and learning rate: the surrogate is theta after 10 of those steps, minus theta."""
    import jax
    import jax.numpy as jnp

    from sigmascope.optimizers import updates
    from sigmascope.recipes import kurenkov2021

    method = next(m for m in kurenkov2021.METHODS if m.slug == "guided-es")
    task = method.task("steps")
    assert task.constants["simulator_rule"] == "fromage 0.0225"
    theta = jnp.asarray(kurenkov2021.start(0))
    policy = Policy.mlp(2 * pendulum.HISTORY, pendulum.HIDDEN, 1, dtype="float32", squash=True)
    point = theta
    for _ in range(10):  # by hand: fromage at the run's learning rate, on the twin's cost
        gradient = jax.grad(pendulum.surrogate_cost)(point, policy, pendulum.SURROGATE_DEFAULTS)
        p_norm, g_norm = jnp.linalg.norm(point), jnp.linalg.norm(gradient)
        point = (point - 0.0225 * gradient * p_norm / g_norm) / jnp.sqrt(1 + 0.0225**2)
    np.testing.assert_allclose(np.asarray(task.surrogate_gradient(theta)), np.asarray(point - theta), rtol=1e-6,
                               atol=1e-9)
    default = landscapes.get("pendulum-swingup-steps-tanh")  # a registered one cannot know the run
    assert default.constants["simulator_rule"] == pendulum.DEFAULT_SIMULATOR_RULE == "adam 0.001"
    assert updates.make_rule("adam", learning_rate=1e-3).init(theta).hyperparams["learning_rate"] == 1e-3
