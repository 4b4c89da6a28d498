"""The normalization baselines' ``run.py`` gives TRPO and PPO on MuJoCo (``VecNormalize``): returns
scaled by the running std of the discounted return, clipped at 10, checked against a numpy
transcription of ``VecNormalize.step_wait`` written from its formulas; the critic then learns
targets of order 1 (PPO's value clipping at 0.2 is meant for them); the record stays in the
environment's units; observations are the landscape's normalized ones
(``optimizers/policy_gradient/normalization.py``, ``train``)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from needed_tools import require_module

from sigmascope import landscapes
from sigmascope.optimizers.policy_gradient.methods import PPO, TRPO
from sigmascope.optimizers.policy_gradient.normalization import ReturnStatistics, normalized_rewards
from sigmascope.optimizers.policy_gradient.train import rollouts_for, train
from sigmascope.optimizers.policy_gradient.trainer import Trainer
from sigmascope.optimizers.run_setup import run_keys

jax.config.update("jax_enable_x64", True)


def vecnormalize(rewards, ended, ret, mean, var, count, gamma=0.99, clip=10.0, epsilon=1e-8):
    """baselines' VecNormalize.step_wait, step by step: ret = ret gamma + r; RunningMeanStd.update(ret)
    (Chan et al.'s parallel moments); r / sqrt(var + eps) clipped; ret zeroed where done."""
    scaled = []
    for reward, done in zip(rewards, ended):
        ret = ret * gamma + reward
        batch_mean, batch_var, batch_count = ret.mean(), ret.var(), ret.size
        delta, total = batch_mean - mean, count + batch_count
        mean = mean + delta * batch_count / total
        var = (var * count + batch_var * batch_count + delta ** 2 * count * batch_count / total) / total
        count = total
        scaled.append(np.clip(reward / np.sqrt(var + epsilon), -clip, clip))
        ret = np.where(done, 0.0, ret)
    return np.array(scaled), (ret, mean, var, count)


def test_rewards_are_scaled_as_vecnormalize_scales_them_across_batches():
    rng = np.random.default_rng(0)
    steps, environments = 40, 3
    state = (np.zeros(environments), 0.0, 1.0, 1e-4)  # RunningMeanStd's start, no return yet
    statistics = ReturnStatistics.start(environments, jnp.float64)
    for batch in range(2):  # the statistics and the running returns carry over to the next batch
        rewards = rng.normal(5.0, 3.0, (steps, environments))
        rewards[5, 1] += 1e4 * batch  # a spike in the second batch, far beyond 10 running stds: clipped
        ended = rng.random((steps, environments)) < 0.1
        expected, state = vecnormalize(rewards, ended, *state)
        scaled, statistics = normalized_rewards(rewards, ended, statistics, 0.99, 10.0)
        np.testing.assert_allclose(np.asarray(scaled), expected, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.asarray(statistics.discounted), state[0], rtol=1e-10)
        np.testing.assert_allclose([statistics.mean, statistics.var, statistics.count], state[1:], rtol=1e-10)
    assert np.abs(expected).max() == 10.0  # the clip was reached
    assert float(statistics.count) == pytest.approx(1e-4 + 2 * steps * environments)


def _one_update(method, landscape):
    """(the value targets of PPO's first batch, the critic's values before and after the update)."""
    optimizer_key, eval_key, _ = run_keys(0)
    theta0 = jnp.asarray(landscape.task.policy.initial_uniform(seed=0))
    trainer = Trainer(method, rollouts_for(landscape, method.environments), landscape, theta0, optimizer_key, eval_key)
    seen = {}
    update = trainer._update

    def watched(batch, key, t, iterations):
        seen["targets"] = np.asarray(batch.returns)
        seen["before"] = np.asarray(trainer.values(trainer.value_params, batch.observations))
        update(batch, key, t, iterations)
        seen["after"] = np.asarray(trainer.values(trainer.value_params, batch.observations))

    trainer._update = watched
    trainer.iteration(0, 10)
    return seen["targets"], seen["before"], seen["after"]


def test_ppos_critic_learns_normalized_returns_where_raw_ones_barely_move_it():
    """jax:Pendulum-v1 (returns of order -100 per 200 steps, discounted): with the returns
    normalized the targets are of order 1, and one PPO update closes a good part of the gap
    between the critic and them (measured: 0.14 in float64, 0.32 in float32); raw, ppo2's value
    clipping at 0.2 holds each prediction within 0.2 of the old one against targets near -100
    (0.002 of the gap)."""
    landscape = landscapes.get("jax:Pendulum-v1", {"hidden": [8], "squash": False})
    closed = {}
    for normalize in (True, False):
        method = PPO(nsteps=512, nminibatches=4, environments=2, normalize_returns=normalize)
        targets, before, after = _one_update(method, landscape)
        closed[normalize] = np.mean(np.abs(after - before)) / np.mean(np.abs(targets - before))
        assert (targets.std() < 5) if normalize else (targets.std() > 20), (normalize, targets.std())
        assert np.abs(after - before).max() < 0.3  # the clip holds each prediction near its old value
    assert closed[True] > 0.1 and closed[False] < 0.01, closed


@pytest.mark.parametrize("method", [PPO(nsteps=256, nminibatches=4, noptepochs=2, environments=2),
                                    TRPO(timesteps_per_batch=256, environments=2)])
def test_the_record_keeps_the_environments_returns(method):
    """Return normalization changes what the learner sees, not what the record says: the first
    batch's episodes (collected before any update) return the same with it and without, and the
    record's fitness is the landscape's score of its means."""
    landscape = landscapes.get("jax:Pendulum-v1", {"hidden": [4], "squash": False, "episode_steps": 64})
    normalized, raw = (train(dataclasses.replace(method, normalize_returns=flag), landscape, 2, seed=1)
                       for flag in (True, False))
    assert normalized.optimizer["normalize_returns"] is True and raw.optimizer["normalize_returns"] is False
    assert normalized.expected_fitness[0] == raw.expected_fitness[0] < -100  # raw returns, before any update
    assert normalized.fitness[0] == raw.fitness[0]
    assert not np.array_equal(normalized.final_mean, raw.final_mean)  # the update saw other rewards
    scored = landscape.fitness(normalized.final_mean[None], jax.random.fold_in(run_keys(1)[1], 2))
    assert float(np.asarray(scored)[0]) == pytest.approx(normalized.final_fitness)


def test_on_a_normalizing_landscape_the_policy_sees_its_clipped_statistics_and_the_record_keeps_them():
    """Observation normalization is the landscape's (gym: normalize_observations): the policy and
    the critic see (o - mean) / std clipped at +-5 with the statistics frozen for the batch, and
    the record's landscape state is what the landscape scores the final mean with."""
    landscape = landscapes.get("gym:Pendulum-v1", {"normalize_observations": True, "episode_steps": 50})
    method = PPO(nsteps=128, nminibatches=4, noptepochs=1, environments=2)
    optimizer_key, eval_key, _ = run_keys(0)
    trainer = Trainer(method, rollouts_for(landscape, 2), landscape, jnp.asarray(landscape.start), optimizer_key,
                      eval_key)
    seen = []
    update = trainer._update
    trainer._update = lambda batch, *rest: (seen.append(np.asarray(batch.observations)), update(batch, *rest))
    statistics = []
    for t in range(3):
        statistics.append(landscape.task.normalizer.frozen())
        trainer.iteration(t, 3)
    mean, std = statistics[2]
    assert np.abs(seen[2]).max() <= 5.0 and not np.allclose(std, 1.0)
    np.testing.assert_allclose(seen[2].mean(axis=0), 0.0, atol=1.0)  # normalized with the batches' statistics
    record = train(method, landscape, 2, seed=0)
    restored = landscapes.for_record(record)
    np.testing.assert_array_equal(restored.task.normalizer.frozen()[1], landscape.task.normalizer.frozen()[1])


def test_zhang2020_mujocos_policy_gradients_train_on_the_normalizing_landscape():
    """The recipe's TRPO and PPO see normalized observations, as baselines' MuJoCo runs do; the
    evolution strategies keep the paper's raw ones."""
    require_module("mujoco", "mujoco")
    from sigmascope.recipes import zhang2020_mujoco as recipe

    task = recipe.TASKS[0]
    assert task.landscape().task.normalizer is None
    normalizing = task.landscape(normalize_observations=True)
    assert normalizing.task.normalizer is not None and normalizing.dimension == task.landscape().dimension
