"""Humanoid-v5 parity: our batched episodes give gymnasium's returns, episode for episode."""

import gymnasium
import numpy as np
import pytest

from landscapes.mujoco import Policy
from landscapes.mujoco.humanoid import ACTIONS, OBSERVATIONS, HumanoidTask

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
