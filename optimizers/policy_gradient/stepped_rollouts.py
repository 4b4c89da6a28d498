"""Rollouts of a stochastic policy on a landscape whose episodes step in Python and C (``gym:``
tasks, the humanoid, the MuJoCo pendulum), for the policy-gradient baselines:
``rollouts.JaxRollouts``' contract in numpy.

N episode slots of the landscape's task (``steppers``: the same physics, observations, rewards
and batching as its ES episodes) step in lockstep; the episodes count their own steps up to the
landscape's ``episode_steps``. The policy is the landscape's network in numpy, its noise as
``rollouts``' module docstring says (Gaussian on the outputs, the landscape's action map,
clipped to the bounds; or a category drawn from softmax(outputs)). Resets take the seeds
``gym_env.episode_seeds`` draws from the collection's key, one per episode in the order the
episodes begin, so a run is reproducible. With observation normalization (a ``gym:``
landscape's ``normalize_observations``, the humanoid's), the landscape's running statistics
normalize what the policy sees, frozen for a collection and then updated from all of its raw
observations, as baselines' TRPO updates its running mean and variance from each batch.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from sigmascope.optimizers.policy_gradient.rollouts import Environments, Trajectory, network_outputs


class SteppedRollouts:
    """Collects ``Trajectory`` batches of a landscape's episodes under its policy:
    ``for_gym`` (a ``gym:`` landscape's task), ``for_humanoid`` and ``for_pendulum`` make one.
    ``make_steps(count, seed)`` makes the episode slots (a ``steppers`` class); ``env_actions``
    maps the policy's actions (N, a) to the env's (the landscape's action map, clipped).
    ``normalizer`` (the landscape's running observation statistics, Salimans et al. 2017): the
    policy sees observations normalized with its statistics frozen for a collection, and
    ``sums`` holds the collection's raw observation sums for the trainer to add afterwards."""

    def __init__(self, make_steps, policy, episode_steps: int, env_actions, discrete: bool, environments: int,
                 normalizer=None):
        self.make_steps, self.policy, self.episode_steps = make_steps, policy, episode_steps
        self.env_actions, self.discrete, self.normalizer = env_actions, discrete, normalizer
        self.count = int(environments)
        self.action_size = policy.sizes[-1]
        self.steps, self.seeds, self.sums = None, iter(()), None

    @classmethod
    def for_gym(cls, landscape_task, environments: int) -> SteppedRollouts:
        from sigmascope.optimizers.policy_gradient.steppers import GymSteps

        episodes = landscape_task.task  # the GymEpisodes: env id, policy, action map, step limit, threads
        space = episodes.actions

        def env_actions(actions):
            if space.discrete:
                return (np.asarray(actions) + space.start).tolist()
            mapped = np.clip(space.centre + space.half_width * actions, space.low, space.high)
            return list(mapped.reshape(len(actions), *space.shape))

        return cls(lambda count, seed: GymSteps(episodes, count), episodes.policy, episodes.episode_steps,
                   env_actions, space.discrete, environments, landscape_task.normalizer)

    @classmethod
    def for_humanoid(cls, landscape_task, environments: int) -> SteppedRollouts:
        from sigmascope.optimizers.policy_gradient.steppers import HumanoidSteps

        task = landscape_task.task  # HumanoidTask: ctrl = the action, clipped here to the actuators' range
        low, high = task.model.actuator_ctrlrange.T
        return cls(lambda count, seed: HumanoidSteps(task, count), task.policy, task.episode_steps,
                   lambda actions: np.clip(actions, low, high), False, environments, landscape_task.normalizer)

    @classmethod
    def for_pendulum(cls, landscape_task, environments: int) -> SteppedRollouts:
        from sigmascope.optimizers.policy_gradient.steppers import PendulumSteps

        rig = landscape_task.task  # PendulumRig: the current the policy outputs, clipped to the limit
        limit = rig.rig.current_limit
        return cls(lambda count, seed: PendulumSteps(rig, count, seed), rig.policy, rig.rig.steps,
                   lambda actions: np.clip(actions, -limit, limit), False, environments)

    @property
    def outputs(self):
        """The network's outputs (B, a), in JAX (the policy-gradient updates differentiate them)."""
        return network_outputs(self.policy)

    def collector(self):
        return self.collect  # numpy: nothing to compile

    def start(self, key) -> Environments:
        from sigmascope.landscapes.gym_env import episode_seeds

        seeds = episode_seeds(key, 2**20)  # episodes begin in order; plenty of seeds
        self.steps = self.make_steps(self.count, int(seeds[-1]))  # the last seed draws the slots' own noise
        self.seeds = iter(seeds[:-1].tolist())
        observations = np.stack([self.steps.restart(i, next(self.seeds)) for i in range(self.count)])
        return Environments(observations, np.zeros(self.count, np.int64), np.zeros(self.count))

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
        """``steps`` steps of every slot under the stochastic policy of ``params``."""
        from sigmascope.landscapes.mujoco.policy import normalize

        policy, count, slots = self.policy, self.count, self.steps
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
            rewards, terminated = slots.step(self.env_actions(actions))
            moved = slots.observations()
            elapsed, returns = elapsed + 1, returns + rewards
            ended = terminated | (elapsed >= self.episode_steps)
            for name, value in (("observations", seen(observations)), ("actions", actions), ("log_probs", log_probs),
                                ("rewards", rewards), ("terminated", terminated), ("ended", ended),
                                ("next_observations", seen(moved)),
                                ("episode_returns", np.where(ended, returns, np.nan))):
                fields[name].append(value)
            observations = moved.copy()  # the trajectory keeps ``moved``; restarts write over this one
            for i in np.flatnonzero(ended):
                observations[i] = slots.restart(int(i), next(self.seeds))
            elapsed, returns = np.where(ended, 0, elapsed), np.where(ended, 0.0, returns)
        trajectory = Trajectory(**{name: np.stack(values) for name, values in fields.items()})
        return Environments(observations, elapsed, returns), trajectory
