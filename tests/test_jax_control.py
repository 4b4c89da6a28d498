"""gymnasium's classic control in JAX (``landscapes.jax_control``): trajectories equal gymnasium's
own from the same state under the same policy (``gym:X``'s policy and action mapping), the
landscape compiles and batches, draws its initial states from the key, averages its episodes,
learns inside one fused call, and names the environments it has."""

import functools

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import optimizers
from sigmascope.landscapes import gym_env
from sigmascope.landscapes.base import LandscapeError
from sigmascope.landscapes.jax_control import ENVIRONMENTS, episode, make
from sigmascope.landscapes.mujoco.policy import Policy


def gymnasium_episode(env_id, hidden, theta, state):
    """One episode in gymnasium (``gymnasium.make``: TimeLimit and checker included) from
    ``state`` set after ``reset``, under ``gym:env_id``'s policy and action mapping, in a plain
    loop: (states, observations, rewards, terminated) with the first state and observation."""
    task = gym_env.make(env_id, hidden=hidden).task.task  # its GymEpisodes: the policy and the ActionMap
    env = gymnasium.make(env_id)
    env.reset(seed=0)
    unwrapped = env.unwrapped
    unwrapped.state = np.array(state, dtype=np.float32 if env_id == "Acrobot-v1" else np.float64)  # as reset's
    observe = getattr(unwrapped, "_get_obs", getattr(unwrapped, "_get_ob", None))
    observation = observe() if observe else np.array(unwrapped.state, dtype=np.float32)
    unpacked = task.policy.unpack(np.asarray(theta, float)[None])
    states, observations, rewards = [np.array(unwrapped.state, float)], [np.asarray(observation, float)], []
    while True:
        action = task.actions(task.policy.act(unpacked, np.asarray(observation, float)[None]))[0]
        observation, reward, terminated, truncated, _ = env.step(action)
        states.append(np.array(unwrapped.state, float))
        observations.append(np.asarray(observation, float))
        rewards.append(float(reward))
        if terminated or truncated:
            return np.array(states), np.array(observations), np.array(rewards), terminated


def _pump(size, inputs, index, actions=3):
    """A linear Discrete policy: the last action when observation[index] > 0, else the first."""
    theta = np.zeros(size)
    theta[(actions - 1) * inputs + index], theta[index] = 1.0, -1.0
    return theta


# (env_id, hidden, theta or (scale, seed) of a random one, initial state or key seed, steps compared)
CASES = [
    ("CartPole-v1", (), (0.5, 1), 0, None),  # falls at once
    ("CartPole-v1", (8,), (1.0, 2), 1, None),
    # A PD controller balances all 500 steps (truncation): the upright pole doubles any rounding
    # difference every 10 steps, so states agree to 1e-9 for 150 steps; return and length whole.
    ("CartPole-v1", (), np.array([0, 0, 0, 0, 0.1, 0.5, 10, 1, 0, 0]), 0, 150),
    ("CartPole-v0", (), np.array([0, 0, 0, 0, 0.1, 0.5, 10, 1, 0, 0]), 0, 150),  # truncated at 200 steps
    ("Pendulum-v1", (), (0.5, 1), 0, None),
    ("Pendulum-v1", (8,), (1.0, 2), 1, None),  # tanh hidden layer and squashed torque
    ("MountainCarContinuous-v0", (), (2.0, 1), 0, None),  # 999 steps (truncation)
    ("MountainCarContinuous-v0", (), np.array([0, 1000.0, 0]), 1, None),  # bang-bang: reaches the goal
    # At the speed limit: numpy computes position + 0.07 in float32 (3 steps clipped, then the goal).
    ("MountainCarContinuous-v0", (), np.array([0, 1000.0, 0]), np.array([-0.5, 0.0695]), None),
    ("Acrobot-v1", (), (1.0, 1), 0, None),  # 500 steps of RK4
    ("Acrobot-v1", (), _pump(21, 6, 5), 2, None),  # torque with the second joint's speed: swings up
    ("MountainCar-v0", (), _pump(9, 2, 1), 0, None),  # pushes with the velocity: reaches the goal
    ("MountainCar-v0", (4,), (1.0, 2), 1, None),
]


@functools.cache
def _landscape(env_id, hidden):
    return make(env_id, hidden=hidden)  # one compiled episode per environment and policy shape


@pytest.mark.parametrize("env_id, hidden, policy, start, compared", CASES)
def test_trajectories_equal_gymnasiums(env_id, hidden, policy, start, compared):
    landscape = _landscape(env_id, hidden)
    theta = policy if isinstance(policy, np.ndarray) else \
        policy[0] * np.random.default_rng(policy[1]).standard_normal(landscape.dimension)
    state = start if isinstance(start, np.ndarray) else \
        np.asarray(landscape.task.env.reset(jax.random.key(start), jnp.float64))
    ours = episode(landscape, theta, state)
    states, observations, rewards, terminated = gymnasium_episode(env_id, hidden, theta, state)
    length = len(rewards)
    assert int(ours["length"]) == length and bool(ours["terminated"][length - 1]) == terminated
    assert ours["counted"][:length].all() and not ours["counted"][length:].any()  # nothing after the end
    assert ours["return"] == pytest.approx(rewards.sum(), abs=1e-9)
    upto = length if compared is None else compared
    np.testing.assert_allclose(ours["states"][:upto + 1], states[:upto + 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours["observations"][:upto + 1], observations[:upto + 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours["rewards"][:upto], rewards[:upto], rtol=0, atol=1e-9)


def test_every_environment_has_gymnasiums_spaces_limits_and_gym_policy():
    for env_id, env in ENVIRONMENTS.items():
        landscape, gym = make(env_id, hidden=[5]), gym_env.make(env_id, hidden=[5])
        reference = gymnasium.make(env_id)
        assert env.max_episode_steps == gymnasium.spec(env_id).max_episode_steps == landscape.constants["episode_steps"]
        assert (env.observation_size,) == reference.observation_space.shape
        assert landscape.dimension == gym.dimension and landscape.start == gym.start  # the same policies
        for name in ("policy_sizes", "layers", "squash", "action_mapping", "observation_shape", "fitness"):
            assert landscape.constants[name] == gym.constants[name], (env_id, name)
        assert landscape.name == f"jax:{env_id}" and landscape.pure_jax and not landscape.deterministic
        assert landscape.constants["dynamics"] == "gymnasium 1.4.0 classic_control, in JAX"
    assert make("Pendulum-v1", name="mine", squash=False).name == "mine"


def test_observation_bounds_are_gymnasiums_and_scaling_is_an_affine_change_of_the_policy():
    """``observation_low``/``high`` equal gymnasium's observation spaces; ``scale_observations``
    maps them onto [-1, 1], so a linear policy W, b on scaled observations is the policy
    W / h, b - W c / h on raw ones (c, h: centre and half-width): the same episode."""
    for env_id, env in ENVIRONMENTS.items():
        space = gymnasium.make(env_id).observation_space
        np.testing.assert_array_equal(np.asarray(env.observation_low, np.float32), space.low, err_msg=env_id)
        np.testing.assert_array_equal(np.asarray(env.observation_high, np.float32), space.high, err_msg=env_id)
    scaled, raw = make("MountainCarContinuous-v0", squash=False, scale_observations=True), \
        make("MountainCarContinuous-v0", squash=False)
    assert "observation_scaling" in scaled.constants and "observation_scaling" not in raw.constants
    assert scaled.description.endswith("scaled observations")
    weights, bias = np.array([0.3, 2.0]), -0.1  # pushes with the (scaled) velocity: reaches the goal
    centre, half = np.array([-0.3, 0.0]), np.array([0.9, 0.07])
    state = np.array([-0.5, 0.0])
    ours = episode(scaled, np.append(weights, bias), state)
    same = episode(raw, np.append(weights / half, bias - weights @ (centre / half)), state)
    assert ours["return"] > 90 and int(ours["length"]) == int(same["length"]) < 999
    np.testing.assert_allclose(ours["actions"], same["actions"], atol=1e-9)
    np.testing.assert_allclose(ours["observations"], same["observations"], atol=1e-12)  # recorded raw


@pytest.mark.parametrize("sizes, squash", [((4, 2), False), ((3, 8, 8, 1), True), ((6, 5, 3), False)])
def test_the_jax_forward_pass_equals_the_numpy_one(sizes, squash):
    policy = Policy(sizes, squash=squash)
    rng = np.random.default_rng(0)
    thetas, observations = rng.standard_normal((5, policy.size)), rng.standard_normal((5, sizes[0]))
    ours = jax.jit(jax.vmap(policy.act_jax))(thetas, observations)
    np.testing.assert_allclose(ours, policy.act(policy.unpack(thetas), observations), rtol=0, atol=1e-12)


def test_fitness_compiles_on_a_batch_and_draws_initial_states_from_the_key():
    landscape = make("Pendulum-v1", episodes=3)  # returns vary continuously with the initial state
    thetas = 0.5 * np.random.default_rng(0).standard_normal((4, landscape.dimension))
    thetas[1] = thetas[0]
    fitness = jax.jit(landscape.fitness_fn)
    first, again, other = (np.asarray(fitness(thetas, jax.random.key(s))) for s in (0, 0, 1))
    assert first.shape == (4,) and np.array_equal(first, again)
    assert np.all(first != other) and first[0] != first[1]  # other keys, other rows: other initial states
    keys = jax.random.split(jax.random.key(0), 4 * 3)  # episode j of row i: keys[3 i + j]
    expected = [np.mean([episode(landscape, thetas[i], landscape.task.env.reset(keys[3 * i + j], jnp.float64))
                         ["return"] for j in range(3)]) for i in range(4)]
    np.testing.assert_allclose(first, expected, rtol=1e-12)
    assert jax.eval_shape(landscape.fitness_fn, thetas.reshape(2, 2, -1), jax.random.key(0)).shape == (2, 2)


def test_parts_and_episode_limits_and_broken_policies():
    landscape = make("CartPole-v1", episode_steps=50)
    balancing = np.array([0, 0, 0, 0, 0.1, 0.5, 10, 1, 0, 0])
    thetas = np.stack([balancing, np.full(10, np.nan), balancing, 0.3 * np.ones(10)])
    whole = np.asarray(jax.jit(landscape.fitness_fn)(thetas, jax.random.key(3)))
    assert whole[0] == whole[2] == 50.0 and np.isnan(whole[1])  # truncated at episode_steps; NaN output
    parts = landscape.parts()
    context = parts.begin(jax.random.key(3), len(thetas))
    pieces = [parts.evaluate(context, thetas[a:b], a)[0] for a, b in ((0, 2), (2, 4))]
    np.testing.assert_allclose(np.concatenate(pieces), whole, rtol=1e-12)


@pytest.mark.slow
def test_openai_es_learns_cartpole_in_one_fused_call():
    """Brax-style: three seeds of OpenAI-ES on a 4-16-2 policy (argmax of two outputs), 20
    iterations of 32 candidates, all one compiled call; each final mean balances the pole all 500
    steps in 10 fresh episodes (measured: 40 seeds of 40 do)."""
    landscape = make("CartPole-v1", hidden=[16])
    es = optimizers.OpenES(sigma=0.1, population_size=32, learning_rate=0.05)
    records = optimizers.run_fused(es, landscape, 20, seeds=[0, 1, 2])
    assert all(record.run["runner"] == "fused" and record.run["fused_runs"] == 3 for record in records)
    means = np.stack([record.arrays["final_mean"] for record in records])
    returns = np.asarray(jax.jit(landscape.fitness_fn)(np.repeat(means[:, None], 10, axis=1), jax.random.key(99)))
    assert returns.min() >= 475 and min(record.final_fitness for record in records) >= 475
    assert max(record.arrays["fitness"][0] for record in records) < 200  # it learned: the start falls (33-113)


def test_errors():
    with pytest.raises(LandscapeError, match="unknown JAX classic-control environment 'Hopper-v5'.*"
                                             "CartPole-v1, CartPole-v0, Pendulum-v1, MountainCarContinuous-v0"):
        make("Hopper-v5")
    with pytest.raises(LandscapeError, match="episode_steps must be an integer >= 1"):
        make("CartPole-v1", episode_steps=0)
    with pytest.raises(LandscapeError, match="episodes must be an integer >= 1"):
        make("CartPole-v1", episodes=1.5)
    with pytest.raises(LandscapeError, match="stochastic: pass a random key"):
        make("Acrobot-v1").fitness(np.zeros((1, 21)))
    with pytest.raises(LandscapeError, match="scale_observations must be true or false"):
        make("Pendulum-v1", scale_observations="yes")
    with pytest.raises(LandscapeError, match="not a JAX classic-control landscape"):
        episode(gym_env.make("CartPole-v1"), np.zeros(10), np.zeros(4))


def test_mountain_car_continuous_beyond_its_bounds_rounds_as_gymnasium():
    """An action beyond [-1, 1] makes gymnasium's force the Python float bound, so its float32
    velocity and position stay float32 through the update (classic_control's docstring): ours
    equals gymnasium's states bit for bit over 300 such steps (the rounding before parted from it by 6e-8)."""
    env = ENVIRONMENTS["MountainCarContinuous-v0"]
    gym = gymnasium.make("MountainCarContinuous-v0").unwrapped
    gym.reset(seed=4)
    rng, step = np.random.default_rng(4), jax.jit(env.step)
    state, first, compared = jnp.asarray(np.array(gym.state, float)), True, 0
    for _ in range(300):
        push = 1.5 if gym.state[1] > 0 else -1.5
        action = np.array([push if rng.random() < 0.7 else rng.uniform(-1.5, 1.5)])
        _, _, terminated, _, _ = gym.step(action)
        state, _, ours_terminated = step(state, jnp.asarray(action), first)
        assert np.array_equal(np.asarray(state), np.array(gym.state, float)) and bool(ours_terminated) == terminated
        first, compared = False, compared + 1
        if terminated:
            gym.reset(seed=5)
            state, first = jnp.asarray(np.array(gym.state, float)), True
    assert compared == 300
