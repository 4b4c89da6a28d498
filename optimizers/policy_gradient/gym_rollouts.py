"""Rollouts of a stochastic policy on a ``gym:`` landscape (classic control or MuJoCo), for the
policy-gradient baselines: ``rollouts.JaxRollouts``' contract in numpy, since gymnasium's
environments step in Python.

N instances of the landscape's environment (made as ``gym_env`` makes them: no TimeLimit, the
episodes count their own steps up to the landscape's ``episode_steps``) step in lockstep; the
policy is the landscape's network in numpy, its noise as ``rollouts``' module docstring says
(Gaussian on the outputs, the landscape's action map, clipped to the bounds; or a category drawn
from softmax(outputs)). Resets take the seeds ``gym_env.episode_seeds`` draws from the
collection's key, one per episode in the order the episodes begin, so a run is reproducible.
Landscapes with observation normalization are not supported yet (their statistics are the
landscape's state, which the trainer would have to keep learning and record).
"""

from __future__ import annotations

import math

import jax
import numpy as np

from sigmascope.optimizers.policy_gradient.rollouts import Environments, Trajectory


class GymRollouts:
    """Collects ``Trajectory`` batches of a ``gym:`` landscape's episodes (``landscape.task``)."""

    def __init__(self, landscape_task, environments: int):
        from sigmascope.landscapes.gym_env import _make_env

        self.episodes = landscape_task.task  # the GymEpisodes: env id, policy, action map, step limit
        self.task = self.episodes  # what the trainer reads: .policy, .actions (outputs, discrete)
        self.count = int(environments)
        self.discrete = self.episodes.actions.discrete
        self.envs = [_make_env(self.episodes.env_id) for _ in range(self.count)]
        self.seeds = iter(())

    def outputs(self, theta, observations):
        """The network's outputs (B, a), in JAX (the policy-gradient updates differentiate them)."""
        return jax.vmap(self.episodes.policy.act_jax, in_axes=(None, 0))(theta, observations)

    def collector(self):
        return self.collect  # numpy: nothing to compile

    def start(self, key) -> Environments:
        from sigmascope.landscapes.gym_env import episode_seeds

        self.seeds = iter(episode_seeds(key, 2**20).tolist())  # episodes begin in order; plenty of seeds
        observations = np.stack([self._reset(env) for env in self.envs])
        return Environments(observations, np.zeros(self.count, np.int64), np.zeros(self.count))

    def _reset(self, env) -> np.ndarray:
        observation, _ = env.reset(seed=int(next(self.seeds)))
        return np.asarray(observation, float).ravel()

    def _sample(self, rng, outputs, log_std):
        """(policy actions, their log-probabilities) for outputs (N, a)."""
        if self.discrete:
            shifted = outputs - outputs.max(axis=1, keepdims=True)
            log_p = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))
            actions = np.array([rng.choice(len(row), p=np.exp(row)) for row in log_p])
            return actions, log_p[np.arange(len(actions)), actions]
        std = np.exp(log_std)
        noise = rng.standard_normal(outputs.shape)
        log_prob = -0.5 * (noise ** 2).sum(axis=1) - log_std.sum() - outputs.shape[1] * 0.5 * math.log(2 * math.pi)
        return outputs + std * noise, log_prob

    def _env_actions(self, actions) -> list:
        space = self.episodes.actions
        if self.discrete:
            return (np.asarray(actions) + space.start).tolist()
        mapped = np.clip(space.centre + space.half_width * actions, space.low, space.high)
        return list(mapped.reshape(len(actions), *space.shape))

    def collect(self, params, environments: Environments, key, steps: int) -> tuple[Environments, Trajectory]:
        """``steps`` steps of every environment under the stochastic policy of ``params``."""
        policy, count = self.episodes.policy, self.count
        theta = np.asarray(params["theta"], float)
        log_std = None if self.discrete else np.asarray(params["log_std"], float)
        unpacked = policy.unpack(np.repeat(theta[None], count, 0))
        rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).tolist())
        observations, elapsed, returns = (np.array(a) for a in environments)
        fields = {name: [] for name in Trajectory._fields}
        for _ in range(steps):
            outputs = policy.act(unpacked, observations)
            actions, log_probs = self._sample(rng, outputs, log_std)
            moved, rewards, terminated = np.empty_like(observations), np.zeros(count), np.zeros(count, bool)
            for n, (env, action) in enumerate(zip(self.envs, self._env_actions(actions))):
                observation, reward, terminated[n], _, _ = env.step(action)
                moved[n], rewards[n] = np.asarray(observation, float).ravel(), float(reward)
            elapsed, returns = elapsed + 1, returns + rewards
            ended = terminated | (elapsed >= self.episodes.episode_steps)
            for name, value in (("observations", observations), ("actions", actions), ("log_probs", log_probs),
                                ("rewards", rewards), ("terminated", terminated), ("ended", ended),
                                ("next_observations", moved), ("episode_returns", np.where(ended, returns, np.nan))):
                fields[name].append(value)
            observations = np.stack([self._reset(env) if done else row
                                     for env, done, row in zip(self.envs, ended, moved)])
            elapsed, returns = np.where(ended, 0, elapsed), np.where(ended, 0.0, returns)
        trajectory = Trajectory(**{name: np.stack(values) for name, values in fields.items()})
        return Environments(observations, elapsed, returns), trajectory
