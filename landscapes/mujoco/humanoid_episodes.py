"""``Episodic`` for the humanoid landscape (``base.Episodic``): the policy-gradient baselines
step slots of the humanoid task's own episode batch (``HumanoidTask``: Humanoid-v5's physics,
observation, reward and health, checked against gymnasium), one MjData per slot, stepped by the
task's threads (MuJoCo releases the GIL). ``humanoid``'s landscape class mixes it in."""

from __future__ import annotations

import numpy as np


class HumanoidSlots:
    """``count`` slots of the humanoid task's episode batch (``EpisodeSlots``), each restarted
    before use; the caller truncates, so a slot alive is a slot not in a terminal state."""

    def __init__(self, task, count: int, episode_batch, worst_fitness: float):
        from concurrent.futures import ThreadPoolExecutor

        self.batch = episode_batch(task, np.zeros(count, np.int64))  # every slot is restarted before use
        self.batch.episode_steps = np.iinfo(np.int64).max  # the collector truncates: alive means not terminal
        self.threads, self.chunks = task.threads, [np.arange(k, count, task.threads) for k in range(task.threads)]
        self.pool = ThreadPoolExecutor(task.threads) if task.threads > 1 else None
        self.worst, self.truncated = worst_fitness, np.zeros(count, bool)

    def observations(self) -> np.ndarray:
        return self.batch.observations.copy()

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.batch.restart(i, seed)
        return self.batch.observations[i]

    def snapshot(self) -> dict[str, np.ndarray]:
        """Every slot mid-episode as arrays (``EpisodeSlots.snapshot``): its MjData
        (``saved_data``), observation, steps so far and whether it is alive."""
        from sigmascope.landscapes.mujoco import saved_data

        batch = self.batch
        return {**saved_data.saved(batch.models[0], batch.datas), "observations": batch.observations.copy(),
                "lengths": batch.lengths.copy(), "alive": batch.alive.copy(), "unstable": batch.unstable.copy()}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        from sigmascope.landscapes.mujoco import saved_data

        batch = self.batch
        saved_data.restore(batch.models, batch.datas, arrays)
        for name in ("observations", "lengths", "alive", "unstable"):
            getattr(batch, name)[...] = arrays[name]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        batch, actions = self.batch, np.asarray(actions, float)
        batch.rewards[:] = 0.0
        batch.end_broken(actions)
        if self.pool is None:
            batch.advance(self.chunks[0], actions)
        else:
            list(self.pool.map(batch.advance, self.chunks, [actions] * self.threads))
        return np.where(batch.unstable, self.worst, batch.rewards), ~batch.alive, self.truncated.copy()


class EpisodicHumanoid:
    """``Episodic`` of the humanoid landscape's functions (``humanoid``), whose ``task`` is the
    ``HumanoidTask``, ``policy`` and ``normalizer`` the landscape's, and ``episode_batch`` and
    ``worst_fitness`` the batch class its fitness's episodes run in and an unstable step's reward:
    ctrl is the action, clipped to the actuators' range."""

    discrete = False

    @property
    def episode_steps(self) -> int:
        return self.task.episode_steps

    def env_actions(self, actions) -> np.ndarray:
        low, high = self.task.model.actuator_ctrlrange.T
        return np.clip(actions, low, high)

    def episode_slots(self, count: int, seed: int) -> HumanoidSlots:
        return HumanoidSlots(self.task, count, self.episode_batch, self.worst_fitness)
