"""Rollouts of a stochastic policy on a ``gym:`` landscape (classic control or MuJoCo), for the
policy-gradient baselines: ``rollouts.JaxRollouts``' contract in numpy, since gymnasium's
environments step in Python.

N instances of the landscape's environment (made as ``gym_env`` makes them: no TimeLimit, the
episodes count their own steps up to the landscape's ``episode_steps``) step in lockstep; the
policy is the landscape's network in numpy, its noise as ``rollouts``' module docstring says
(Gaussian on the outputs, the landscape's action map, clipped to the bounds; or a category drawn
from softmax(outputs)). Resets take the seeds ``gym_env.episode_seeds`` draws from the
collection's key, one per episode in the order the episodes begin, so a run is reproducible.
With observation normalization (a ``gym:`` landscape's ``normalize_observations``, the
humanoid's), the landscape's running statistics normalize what the policy sees, frozen for a
collection and then updated from all of its raw observations, as baselines' TRPO updates its
running mean and variance from each batch.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from sigmascope.optimizers.policy_gradient.rollouts import Environments, Trajectory, network_outputs


class GymRollouts:
    """Collects ``Trajectory`` batches of gymnasium episodes of one env id under the landscape's
    policy: ``for_gym`` (a ``gym:`` landscape's task) and ``for_humanoid`` (the humanoid's, whose
    physics, observations, reward and termination are Humanoid-v5's) make one. ``normalizer``
    (the landscape's running observation statistics, Salimans et al. 2017): the policy sees
    observations normalized with its statistics frozen for a collection, and ``sums`` holds the
    collection's raw observation sums for the trainer to add to them afterwards."""

    def __init__(self, env_id: str, policy, episode_steps: int, env_actions, discrete: bool, environments: int,
                 normalizer=None):
        from sigmascope.landscapes.gym_env import make_env

        self.policy, self.episode_steps, self.env_actions = policy, episode_steps, env_actions
        self.discrete, self.count, self.normalizer = discrete, int(environments), normalizer
        self.action_size = policy.sizes[-1]
        self.envs = [make_env(env_id) for _ in range(self.count)]
        self.seeds, self.sums = iter(()), None

    @classmethod
    def for_gym(cls, landscape_task, environments: int) -> GymRollouts:
        episodes = landscape_task.task  # the GymEpisodes: env id, policy, action map, step limit
        space = episodes.actions

        def env_actions(actions):
            if space.discrete:
                return (np.asarray(actions) + space.start).tolist()
            mapped = np.clip(space.centre + space.half_width * actions, space.low, space.high)
            return list(mapped.reshape(len(actions), *space.shape))

        return cls(episodes.env_id, episodes.policy, episodes.episode_steps, env_actions, space.discrete, environments,
                   landscape_task.normalizer)

    @classmethod
    def for_humanoid(cls, landscape_task, environments: int) -> GymRollouts:
        task = landscape_task.task  # HumanoidTask: ctrl = the policy's output, clamped by MuJoCo to its range
        low, high = task.model.actuator_ctrlrange.T

        def env_actions(actions):
            return list(np.clip(actions, low, high))

        return cls("Humanoid-v5", task.policy, task.episode_steps, env_actions, False, environments,
                   landscape_task.normalizer)

    @property
    def outputs(self):
        """The network's outputs (B, a), in JAX (the policy-gradient updates differentiate them)."""
        return network_outputs(self.policy)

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

    def collect(self, params, environments: Environments, key, steps: int) -> tuple[Environments, Trajectory]:
        """``steps`` steps of every environment under the stochastic policy of ``params``."""
        from sigmascope.landscapes.mujoco.policy import normalize

        policy, count = self.policy, self.count
        statistics = self.normalizer.frozen() if self.normalizer is not None else None
        seen = (lambda raw: raw) if statistics is None else (lambda raw: normalize(raw, *statistics))
        theta = np.asarray(params["theta"], float)
        log_std = None if self.discrete else np.asarray(params["log_std"], float)
        unpacked = policy.unpack(np.repeat(theta[None], count, 0))
        rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).tolist())
        observations, elapsed, returns = (np.array(a) for a in environments)
        fields = {name: [] for name in Trajectory._fields}
        size = observations.shape[1]
        self.sums = (np.zeros(size), np.zeros(size), 0)
        for _ in range(steps):
            self.sums = (self.sums[0] + observations.sum(axis=0), self.sums[1] + (observations ** 2).sum(axis=0),
                         self.sums[2] + count)
            outputs = policy.act(unpacked, seen(observations))
            actions, log_probs = self._sample(rng, outputs, log_std)
            moved, rewards, terminated = np.empty_like(observations), np.zeros(count), np.zeros(count, bool)
            for n, (env, action) in enumerate(zip(self.envs, self.env_actions(actions))):
                observation, reward, terminated[n], _, _ = env.step(action)
                moved[n], rewards[n] = np.asarray(observation, float).ravel(), float(reward)
            elapsed, returns = elapsed + 1, returns + rewards
            ended = terminated | (elapsed >= self.episode_steps)
            for name, value in (("observations", seen(observations)), ("actions", actions), ("log_probs", log_probs),
                                ("rewards", rewards), ("terminated", terminated), ("ended", ended),
                                ("next_observations", seen(moved)),
                                ("episode_returns", np.where(ended, returns, np.nan))):
                fields[name].append(value)
            observations = np.stack([self._reset(env) if done else row
                                     for env, done, row in zip(self.envs, ended, moved)])
            elapsed, returns = np.where(ended, 0, elapsed), np.where(ended, 0.0, returns)
        trajectory = Trajectory(**{name: np.stack(values) for name, values in fields.items()})
        return Environments(observations, elapsed, returns), trajectory
