"""Step-by-step environments for the policy-gradient rollouts (``stepped_rollouts``): N episode
slots of a landscape's task, advanced together one environment step per call, each slot begun
again when the collector says its episode ended. They step the same episodes the evolution
strategies score (same physics, observation, reward, action map), in the same batched way:

- ``GymSteps``: gymnasium instances of a ``gym:`` landscape's env id, stepped by the landscape's
  thread pool when it has one (``threads``), as its ES episodes are;
- ``HumanoidSteps``: the humanoid task's own batch (``HumanoidTask``: Humanoid-v5's physics,
  observation, reward and health, checked against gymnasium), one MjData per slot, stepped by
  the task's threads (MuJoCo releases the GIL);
- ``PendulumSteps``: the MuJoCo pendulum rig's batched physics (all slots in one MuJoCo
  ``rollout`` call per control step), its observed history, sensor noise and actuation delay;
  the reward of a step is its share of the swing-up cost, -(E_t - E_target)^2 in J^2, so an
  episode's return is the landscape's fitness.

The contract: ``observations()`` (N, d) raw observations now (what the slots show after the
last step or restart); ``restart(i, seed)`` begins slot i's next episode from reset seed
``seed`` and returns its first observation (d,); ``step(actions)`` advances every slot by one
env step with its row of ``actions`` (the env's actions, already mapped and clipped) and returns
the rewards (N,) and which slots reached a terminal state (N,). Step limits are the collector's.
A slot whose physics turns unstable (non-finite, or MuJoCo's bad-acceleration warning) ends as
terminal with the task's ``WORST_FITNESS`` as the step's reward: the landscape's score of an
unstable episode, which the policy gradient then learns to avoid.
"""

from __future__ import annotations

import numpy as np


def _chunks(count: int, threads: int) -> list[list[int]]:
    """Thread k steps slots k, k + threads, ...: a fixed split, so results never depend on timing."""
    return [list(range(k, count, threads)) for k in range(threads)]


class GymSteps:
    """``count`` gymnasium instances of a ``gym:`` landscape's task (``GymEpisodes``)."""

    def __init__(self, episodes, count: int):
        from sigmascope.landscapes.gym_env import make_env

        self.envs = [make_env(episodes.env_id) for _ in range(count)]
        self.pool, self.chunks = episodes.pool, _chunks(count, episodes.threads)
        self.current = np.zeros((count, episodes.observation_size))
        self.rewards, self.terminated = np.zeros(count), np.zeros(count, bool)

    def observations(self) -> np.ndarray:
        return self.current.copy()

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.current[i] = np.asarray(self.envs[i].reset(seed=seed)[0], float).ravel()
        return self.current[i]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray]:
        def advance(slots):
            for i in slots:
                observation, reward, self.terminated[i], _, _ = self.envs[i].step(actions[i])
                self.current[i], self.rewards[i] = np.asarray(observation, float).ravel(), float(reward)

        if self.pool is None:
            advance(range(len(self.envs)))
        else:
            list(self.pool.map(advance, self.chunks))
        return self.rewards.copy(), self.terminated.copy()


class HumanoidSteps:
    """``count`` slots of the humanoid task's episode batch (``landscapes.mujoco.humanoid``)."""

    def __init__(self, task, count: int):
        from concurrent.futures import ThreadPoolExecutor

        from sigmascope.landscapes.mujoco.humanoid import WORST_FITNESS, _EpisodeBatch

        self.batch = _EpisodeBatch(task, np.zeros(count, np.int64))  # every slot is restarted before use
        self.batch.episode_steps = np.iinfo(np.int64).max  # the collector truncates: alive means not terminal
        self.threads, self.chunks = task.threads, [np.arange(k, count, task.threads) for k in range(task.threads)]
        self.pool = ThreadPoolExecutor(task.threads) if task.threads > 1 else None
        self.worst = WORST_FITNESS

    def observations(self) -> np.ndarray:
        return self.batch.observations.copy()

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.batch.restart(i, seed)
        return self.batch.observations[i]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray]:
        batch, actions = self.batch, np.asarray(actions, float)
        batch.rewards[:] = 0.0
        batch.end_broken(actions)
        if self.pool is None:
            batch.advance(self.chunks[0], actions)
        else:
            list(self.pool.map(batch.advance, self.chunks, [actions] * self.threads))
        return np.where(batch.unstable, self.worst, batch.rewards), ~batch.alive


class PendulumSteps:
    """``count`` slots of the MuJoCo pendulum rig (``landscapes.mujoco.pendulum.PendulumRig``),
    each episode from hanging at rest; ``seed`` draws the sensor noise, if the rig has any."""

    def __init__(self, task, count: int, seed: int):
        from sigmascope.landscapes.mujoco.batch import ActuationDelay, BatchedPhysics
        from sigmascope.landscapes.mujoco.pendulum import WORST_FITNESS, _ObservedHistory

        self.rig = task.rig
        self.physics = BatchedPhysics(task.model, count)
        self.resting_state = self.physics.state[0].copy()
        self.history = _ObservedHistory(count, 0.0, seed)  # noise-free history; the noise is drawn per reading here
        self.resting_pairs = self.history.pairs[0].copy()
        self.delay = ActuationDelay(self.rig.delay, count)
        self.rng, self.worst = np.random.default_rng(seed), WORST_FITNESS

    def _read(self, pairs: np.ndarray) -> np.ndarray:
        noise = self.rig.sensor_noise
        return pairs + noise * self.rng.standard_normal(pairs.shape) if noise else pairs.copy()

    def observations(self) -> np.ndarray:
        return self._read(self.history.pairs)

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.physics.state[i], self.history.pairs[i] = self.resting_state, self.resting_pairs
        self.delay.pending[:, i] = 0.0
        return self._read(self.history.pairs[i])

    def step(self, actions) -> tuple[np.ndarray, np.ndarray]:
        rig, physics = self.rig, self.physics
        command = self.delay.apply(np.asarray(actions, float)[:, 0])
        state = physics.step(command[:, None])
        angle, velocity = state[:, physics.qpos_column].copy(), state[:, physics.qvel_column].copy()
        self.history.push(angle, velocity)
        with np.errstate(invalid="ignore", over="ignore"):
            rewards = -(0.5 * rig.inertia * velocity ** 2 - rig.mgl * np.cos(angle)) ** 2  # J^2: the cost's step
        unstable = ~np.isfinite(rewards)
        return np.where(unstable, self.worst, rewards), unstable
