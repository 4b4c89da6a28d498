"""Humanoid-v5 parity: our batched episodes give gymnasium's returns, episode for episode."""

import gymnasium
import numpy as np
import pytest

from sigmascope.landscapes.mujoco import Policy
from sigmascope.landscapes.mujoco.humanoid import ACTIONS, OBSERVATIONS, HumanoidTask

POLICY = Policy.linear(OBSERVATIONS, ACTIONS)


def fixed_policies(count):
    rng = np.random.default_rng(42)
    return 0.001 * rng.standard_normal((count, POLICY.size))  # actions mostly within the +-0.4 range


def gymnasium_episode(theta, seed):
    """Humanoid-v5 as gymnasium runs it (TimeLimit and its checkers included)."""
    env = gymnasium.make("Humanoid-v5")
    observation, _ = env.reset(seed=seed)
    unpacked = POLICY.unpack(theta[None])
    total, steps = 0.0, 0
    while True:
        action = POLICY.act(unpacked, observation[None])[0]
        observation, reward, terminated, truncated, _ = env.step(action)
        total += reward
        steps += 1
        if terminated or truncated:
            env.close()
            return total, steps


def test_returns_equal_gymnasium_humanoid_v5():
    thetas = fixed_policies(3)
    seeds = [0, 7, 123]
    ours = HumanoidTask(POLICY).episodes(thetas, seeds)
    for theta, seed, our_return, our_length in zip(thetas, seeds, ours.returns, ours.lengths):
        their_return, their_length = gymnasium_episode(theta, seed)
        assert our_length == their_length
        assert our_return == pytest.approx(their_return, rel=1e-6)
    assert not ours.unstable.any()


def test_episodes_do_not_depend_on_the_thread_count_or_the_batch():
    thetas, seeds = fixed_policies(4), [3, 3, 5, 9]
    one = HumanoidTask(POLICY, threads=1).episodes(thetas, seeds)
    two = HumanoidTask(POLICY, threads=2).episodes(thetas, seeds)
    alone = HumanoidTask(POLICY, threads=2).episodes(thetas[2:3], seeds[2:3])
    assert np.array_equal(one.returns, two.returns) and np.array_equal(one.lengths, two.lengths)
    assert one.returns[2] == alone.returns[0]


def test_broken_policies_are_flagged_not_nan():
    thetas = fixed_policies(2)
    thetas[1, 0] = np.nan
    result = HumanoidTask(POLICY).episodes(thetas, [0, 0])
    assert list(result.unstable) == [False, True] and np.all(np.isfinite(result.returns))


def test_the_humanoid_landscape_keeps_its_observation_statistics_in_the_record(tmp_path):
    """Salimans normalization: statistics frozen within a generation, updated after it, saved
    with the run, and restored (frozen) for whoever evaluates the solution later."""
    import jax

    from sigmascope import landscapes
    from sigmascope.landscapes.mujoco import humanoid
    from sigmascope.optimizers import OpenES, RunRecord, run

    landscape = humanoid.make(episode_steps=20, name="humanoid-200")  # a short task for the test
    assert landscape.state()["normalizer"]["count"] == pytest.approx(1e-2)
    record = run(OpenES(sigma=0.02, population_size=4, learning_rate=0.01), landscape, 2, seed=0)
    count = record.landscape_state["normalizer"]["count"]
    # Two generations of 5 episodes (mean + 4) fed the statistics with at least one episode each.
    assert count > 2 * 1 and landscape.state()["normalizer"]["count"] > count  # the final step fed it too
    loaded = RunRecord.load(record.save(tmp_path / "run"))
    assert loaded.landscape_state == record.landscape_state
    frozen = landscape.frozen(loaded.landscape_state)
    key = jax.random.key(3)
    twice = [frozen.fitness(np.stack([loaded.final_mean] * 2), key) for _ in range(2)]
    assert np.array_equal(twice[0], twice[1])  # frozen: evaluating changes nothing
    assert frozen.state() == loaded.landscape_state
    other = landscape.frozen({"normalizer": landscape.state()["normalizer"]})
    assert not np.array_equal(other.fitness(np.stack([loaded.final_mean] * 2), key), twice[0])
    assert landscapes.get("humanoid").dimension == POLICY.size


def test_a_record_without_its_landscape_state_restores_nothing_and_bad_state_is_one_error():
    from sigmascope.landscapes.mujoco import humanoid

    landscape = humanoid.make(episode_steps=5)
    assert landscape.frozen(None) is landscape
    with pytest.raises(ValueError):
        landscape.frozen({"normalizer": {"count": 1, "total": [0.0] * 3, "total_squares": [1.0] * 3}})
