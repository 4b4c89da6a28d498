"""``Episodic`` for ``gym:`` landscapes (``base.Episodic``): the policy-gradient baselines step
the gymnasium instances of a landscape's env id one env step at a time, with the landscape's
policy, action map, step limit and observation normalizer, stepped by its thread pool when it
has one (``threads``), as its ES episodes are. ``gym_env``'s landscape class mixes it in, and
makes its env instances with ``make_env``."""

from __future__ import annotations

import numpy as np


def make_env(env_id: str):
    """One instance of ``env_id`` without gymnasium's TimeLimit, order enforcing and checker
    (the episodes count their own steps), any other wrapper of its spec kept."""
    import gymnasium

    env = gymnasium.make(env_id, max_episode_steps=-1, disable_env_checker=True)
    return env.env if isinstance(env, gymnasium.wrappers.OrderEnforcing) else env


def chunks(count: int, threads: int) -> list[list[int]]:
    """Thread k steps slots k, k + threads, ...: a fixed split, so results never depend on timing."""
    return [list(range(k, count, threads)) for k in range(threads)]


class GymSlots:
    """``count`` gymnasium instances of a ``gym:`` landscape's ``GymEpisodes`` (``EpisodeSlots``)."""

    def __init__(self, episodes, count: int):
        self.envs = [make_env(episodes.env_id) for _ in range(count)]
        self.pool, self.chunks = episodes.pool, chunks(count, episodes.threads)
        self.current = np.zeros((count, episodes.observation_size))
        self.rewards, self.terminated = np.zeros(count), np.zeros(count, bool)
        self.truncated = np.zeros(count, bool)

    def observations(self) -> np.ndarray:
        return self.current.copy()

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.current[i] = np.asarray(self.envs[i].reset(seed=seed)[0], float).ravel()
        return self.current[i]

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        def advance(slots):
            for i in slots:
                observation, reward, self.terminated[i], self.truncated[i], _ = self.envs[i].step(actions[i])
                self.current[i], self.rewards[i] = np.asarray(observation, float).ravel(), float(reward)

        if self.pool is None:
            advance(range(len(self.envs)))
        else:
            list(self.pool.map(advance, self.chunks))
        return self.rewards.copy(), self.terminated.copy(), self.truncated.copy()


    def snapshot(self) -> dict[str, np.ndarray] | None:
        """Every env mid-episode as arrays (``EpisodeSlots.snapshot``), where gymnasium's env
        keeps its state where it can be read: MuJoCo envs their MjData (``mujoco.saved_data``),
        classic-control envs their ``state`` vector. None for any other env: a run on it is
        not checkpointed."""
        unwrapped = [env.unwrapped for env in self.envs]
        kept = {"current": self.current.copy()}
        if all(hasattr(env, "data") and hasattr(env, "model") for env in unwrapped):
            from sigmascope.landscapes.mujoco import saved_data

            return {**kept, **saved_data.saved(unwrapped[0].model, [env.data for env in unwrapped])}
        states = [getattr(env, "state", None) for env in unwrapped]
        if all(state is not None and np.ndim(state) == 1 and np.size(state) for state in states):
            return {**kept, "state": np.stack([np.asarray(state, float) for state in states])}
        return None

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        unwrapped = [env.unwrapped for env in self.envs]
        self.current[...] = arrays["current"]
        if "integration" in arrays:
            from sigmascope.landscapes.mujoco import saved_data

            saved_data.restore([env.model for env in unwrapped], [env.data for env in unwrapped], arrays)
            return
        for env, state in zip(unwrapped, arrays["state"]):
            env.state = np.array(state, dtype=np.asarray(env.state).dtype)


class EpisodicGym:
    """``Episodic`` of a ``gym:`` landscape's functions (``gym_env``), whose ``task`` is the
    ``GymEpisodes`` and ``policy`` and ``normalizer`` are the landscape's."""

    @property
    def episode_steps(self) -> int:
        return self.task.episode_steps

    @property
    def discrete(self) -> bool:
        return self.task.actions.discrete

    def env_actions(self, actions):
        """The env's actions: a category shifted by the space's start, or the action map, clipped."""
        space = self.task.actions
        if space.discrete:
            return (np.asarray(actions) + space.start).tolist()
        mapped = np.clip(space.centre + space.half_width * actions, space.low, space.high)
        return list(mapped.reshape(len(actions), *space.shape))

    def episode_slots(self, count: int, seed: int) -> GymSlots:
        return GymSlots(self.task, count)
