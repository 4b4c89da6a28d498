"""Gymnasium environments as landscapes: returns equal a plain gymnasium loop's, episode for
episode, for each family (Discrete and Box classic control, MuJoCo); seeds from the key;
observation normalization as state, frozen, and in parts; the errors."""

import gymnasium
import jax
import numpy as np
import pytest

from sigmascope.landscapes.base import LandscapeError
from sigmascope.landscapes.gym_env import episode_seeds, make


def plain_return(env_id, theta, seed, squash=True):
    """One episode as anyone would write it: gymnasium.make (TimeLimit and checker included), a
    linear policy y = W o + b (W row-major, then b), argmax for Discrete actions, else
    tanh(y) mapped onto [low, high]; the undiscounted sum of rewards."""
    env = gymnasium.make(env_id)
    observation, _ = env.reset(seed=int(seed))
    space, inputs = env.action_space, observation.size
    outputs = space.n if isinstance(space, gymnasium.spaces.Discrete) else int(np.prod(space.shape))
    weights, bias = theta[:outputs * inputs].reshape(outputs, inputs), theta[outputs * inputs:]
    total = 0.0
    while True:
        y = weights @ np.ravel(observation) + bias
        if isinstance(space, gymnasium.spaces.Discrete):
            action = int(np.argmax(y))
        else:
            low, high = space.low.astype(float), space.high.astype(float)
            action = (high + low) / 2 + (high - low) / 2 * (np.tanh(y) if squash else y)
        observation, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        if terminated or truncated:
            env.close()
            return total


def policies(env_id, count, scale=0.5, seed=1):
    dimension = make(env_id).dimension
    return scale * np.random.default_rng(seed).standard_normal((count, dimension))


FAMILIES = {
    # CartPole: rows of rng(1) that fall at once, balance for a while, and last all 500 steps.
    "CartPole-v1": policies("CartPole-v1", 10)[[0, 8, 6]],
    "Pendulum-v1": policies("Pendulum-v1", 3),
    "MountainCarContinuous-v0": policies("MountainCarContinuous-v0", 3, scale=2.0),
    # A PD controller that balances all 1000 steps (truncation), a perturbed one, a random one.
    "InvertedPendulum-v5": np.array([[0.5, 5, 0.5, 1, 0], [0.5, 4, 0.3, 1, 0.1], [0.3, -1, 0.2, 0.5, 0.2]]),
}


@pytest.mark.parametrize("env_id", list(FAMILIES))
def test_returns_equal_a_plain_gymnasium_loop(env_id):
    thetas, key = FAMILIES[env_id], jax.random.key(5)
    ours = make(env_id).fitness(thetas, key)
    seeds = episode_seeds(key, len(thetas))
    theirs = [plain_return(env_id, theta, seed) for theta, seed in zip(thetas, seeds)]
    assert np.allclose(ours, theirs, rtol=0, atol=1e-9)
    assert len(set(np.round(theirs, 6))) > 1  # different episodes


def test_seeds_come_from_the_key():
    landscape, thetas = make("Pendulum-v1"), FAMILIES["Pendulum-v1"]
    one, two = jax.random.key(1), jax.random.key(2)
    assert np.array_equal(landscape.fitness(thetas, one), landscape.fitness(thetas, one))
    assert np.array_equal(episode_seeds(one, 4), episode_seeds(one, 4))
    assert not set(episode_seeds(one, 4)) & set(episode_seeds(two, 4))
    assert not np.array_equal(landscape.fitness(thetas, one), landscape.fitness(thetas, two))
    assert list(episode_seeds(None, 3)) == [0, 1, 2]
    raw = jax.random.key_data(one)  # a raw uint32 key gives the typed key's seeds
    assert np.array_equal(episode_seeds(raw, 4), episode_seeds(one, 4))
    theirs = [plain_return("Pendulum-v1", theta, seed) for theta, seed in zip(thetas, range(3))]
    assert np.allclose(landscape.fitness_fn(thetas, None), theirs, rtol=0, atol=1e-9)


def test_episodes_average_their_returns():
    thetas, key = FAMILIES["Pendulum-v1"][:2], jax.random.key(3)
    landscape = make("Pendulum-v1", episodes=3)
    seeds = episode_seeds(key, 6).reshape(2, 3)
    expected = [np.mean([plain_return("Pendulum-v1", theta, s) for s in row]) for theta, row in zip(thetas, seeds)]
    assert np.allclose(landscape.fitness(thetas, key), expected, rtol=0, atol=1e-9)
    assert landscape.constants["episodes"] == 3 and "mean return of 3 episodes" in landscape.description


def test_batch_shapes_and_the_landscape_fields():
    landscape = make("CartPole-v1", hidden=(8,))
    assert landscape.name == "gym:CartPole-v1" and landscape.dimension == 4 * 8 + 8 + 8 * 2 + 2
    assert not landscape.deterministic and not landscape.pure_jax and not landscape.replayable
    assert not landscape.stateful
    constants = landscape.constants
    assert constants["env_id"] == "CartPole-v1" and constants["gymnasium_version"] == gymnasium.__version__
    assert constants["policy_sizes"] == [4, 8, 2] and constants["layers"] == [40, 18]
    assert constants["episode_steps"] == 500 and constants["action_mapping"]["space"] == "Discrete"
    thetas = np.stack([np.asarray(landscape.start)] * 6).reshape(2, 3, -1)
    assert landscape.fitness(thetas, jax.random.key(0)).shape == (2, 3)
    short = make("Pendulum-v1", episode_steps=7, name="pendulum-7")
    assert short.name == "pendulum-7" and short.constants["episode_steps"] == 7
    assert short.task.task.episodes(short.start, [0])["lengths"].tolist() == [7]


def test_episodes_do_not_depend_on_the_thread_count_or_the_batch():
    for env_id in ("CartPole-v1", "InvertedPendulum-v5"):
        thetas, key = FAMILIES[env_id], jax.random.key(2)
        one, two = make(env_id, threads=1), make(env_id, threads=2)
        assert np.array_equal(one.fitness(thetas, key), two.fitness(thetas, key))
        alone = one.task.task.episodes(thetas[2:], episode_seeds(key, 3)[2:])["returns"]
        assert alone[0] == one.fitness(thetas, key)[2]


def test_a_broken_policy_gets_nan_not_an_episode():
    thetas = FAMILIES["Pendulum-v1"].copy()
    thetas[1, 0] = np.nan
    fitness = make("Pendulum-v1").fitness(thetas, jax.random.key(0))
    assert np.isnan(fitness[1]) and np.all(np.isfinite(fitness[[0, 2]]))


def test_observation_normalization_is_state_frozen_and_split_in_parts():
    thetas, key = policies("Pendulum-v1", 20, seed=4), jax.random.key(9)
    whole, split = make("Pendulum-v1", episodes=2, normalize_observations=True), \
        make("Pendulum-v1", episodes=2, normalize_observations=True)
    assert whole.stateful and whole.state()["normalizer"]["count"] == pytest.approx(1e-2)
    start = whole.state()
    fitness = whole.fitness(thetas, key)
    # 40 episodes: 4 of them (NORMALIZE_FRACTION) fed 200 observations each.
    assert whole.state()["normalizer"]["count"] == pytest.approx(1e-2 + 800)
    parts = split.parts()
    context = parts.begin(key, len(thetas))
    pieces = [parts.evaluate(context, thetas[a:b], a) for a, b in ((0, 1), (1, 3), (3, 20))]
    parts.finish(context, [extra for _, extra in pieces])
    assert np.array_equal(np.concatenate([f for f, _ in pieces]), fitness)
    assert split.state() == whole.state()
    frozen = whole.frozen(start)
    again = frozen.fitness(thetas, key)
    assert np.array_equal(again, fitness) and frozen.state() == start  # evaluates with it, never changes it
    assert np.array_equal(frozen.fitness(thetas, key), again)
    with pytest.raises(LandscapeError, match="frozen"):
        frozen.load_state(whole.state())
    assert not np.array_equal(whole.fitness(thetas, key), fitness)  # the learnt statistics change what it sees


def test_a_run_record_holds_what_rebuilds_the_landscape(tmp_path):
    from sigmascope.optimizers import OpenES, RunRecord, run
    from sigmascope.util.files import canonical_json

    landscape = make("CartPole-v1", normalize_observations=True)
    record = run(OpenES(sigma=0.1, population_size=4), landscape, 2, seed=0)
    loaded = RunRecord.load(record.save(tmp_path / "run"))
    rebuilt = make("CartPole-v1", normalize_observations=True)
    assert canonical_json(loaded.landscape) == canonical_json(rebuilt.config())
    assert canonical_json(loaded.landscape) != canonical_json(make("CartPole-v1").config())
    mean, key = np.stack([loaded.final_mean] * 2), jax.random.key(4)
    assert np.array_equal(rebuilt.frozen(loaded.landscape_state).fitness(mean, key),
                          landscape.frozen(record.landscape_state).fitness(mean, key))


def test_mujoco_envs_replay_for_viewers():
    landscape, theta = make("InvertedPendulum-v5"), FAMILIES["InvertedPendulum-v5"][2]
    assert landscape.replayable and "mujoco" in landscape.tags
    rollout = landscape.rollout(theta, seed=11)
    steps = len(rollout["reward"])
    assert rollout["xpos"].shape == (steps + 1, 3, 3) and rollout["xquat"].shape == (steps + 1, 3, 4)
    assert rollout["body_names"][1:] == ["cart", "pole"] and rollout["dt"] == pytest.approx(0.04)
    assert rollout["reward"].sum() == pytest.approx(plain_return("InvertedPendulum-v5", theta, 11), abs=1e-9)


class _Probe(gymnasium.Env):
    """One step from a constant observation [1]; the reward encodes the action it was given."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (1,))
    action_space = gymnasium.spaces.Box(np.array([-2.0, -np.inf]), np.array([4.0, np.inf]), dtype=np.float64)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        return np.ones(1, np.float32), float(action[0] + 1000 * action[1]), True, False, {}


class _MultiDiscrete(_Probe):
    action_space = gymnasium.spaces.MultiDiscrete([2, 3])


for _id, _env in (("SigmascopeTest/Probe-v0", _Probe), ("SigmascopeTest/MultiDiscrete-v0", _MultiDiscrete)):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_env, max_episode_steps=5)


def test_box_actions_map_onto_finite_bounds_and_pass_infinite_ones():
    theta = np.array([0.7, -0.3, 0.2, 0.05])  # W = [[0.7], [-0.3]], b = [0.2, 0.05]; the observation is 1
    y = np.array([0.9, -0.25])
    squashed = make("SigmascopeTest/Probe-v0").fitness_fn(theta[None], None)[0]
    assert squashed == pytest.approx(1 + 3 * np.tanh(y[0]) + 1000 * np.tanh(y[1]), abs=1e-12)
    raw = make("SigmascopeTest/Probe-v0", squash=False)
    assert raw.fitness_fn(theta[None], None)[0] == pytest.approx(1 + 3 * y[0] + 1000 * y[1], abs=1e-12)
    assert raw.fitness_fn(10 * theta[None], None)[0] == pytest.approx(4 + 1000 * 10 * y[1], abs=1e-9)  # clipped
    assert raw.constants["action_mapping"]["low"] == [-2.0, None]  # JSON: None where unbounded


def test_clear_errors():
    with pytest.raises(LandscapeError, match="unknown gymnasium environment 'NoSuchEnv-v0'") as error:
        make("NoSuchEnv-v0")
    assert "\n" not in str(error.value)
    with pytest.raises(LandscapeError, match="needs a Box observation space"):
        make("FrozenLake-v1")
    with pytest.raises(LandscapeError, match="unsupported action space MultiDiscrete"):
        make("SigmascopeTest/MultiDiscrete-v0")
    with pytest.raises(LandscapeError, match="episodes must be an integer"):
        make("CartPole-v1", episodes=0)


@pytest.mark.slow
def test_openai_es_balances_cartpole():
    """OpenAI-ES on a linear CartPole policy reaches 475 (of 500) twice in a row within 30
    iterations of 40 candidates: measured for seeds 0-11 (it took 8-21 iterations, 1-2 s)."""
    from sigmascope import optimizers

    landscape = make("CartPole-v1")
    record = optimizers.run(optimizers.OpenES(sigma=0.1, population_size=40, learning_rate=0.05, update="sgd"),
                            landscape, 30, seed=0, stop_at=475.0, stop_patience=2)
    assert record.run["stopped_early"] and record.final_fitness >= 475
    fresh = landscape.fitness(np.stack([np.asarray(record.final_mean)] * 10), jax.random.key(99))
    assert fresh.mean() >= 400
