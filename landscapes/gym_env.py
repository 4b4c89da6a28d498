"""Any gymnasium environment as a landscape: fitness = a policy's undiscounted episode return.

``make("CartPole-v1")`` is the landscape over a policy's parameters (``mujoco/policy.py``'s
layout: linear, or a tanh MLP) whose fitness is the mean over ``episodes`` episodes of the sum of
rewards (the env's units) of an episode of at most ``episode_steps`` steps, ended by termination
or truncation: the return a plain loop (``env.reset(seed=s)``, ``env.step`` until terminated or
truncated) computes.

- Observations: any ``Box`` space, flattened (row-major) to d_0 numbers; with
  ``normalize_observations`` normalized as Salimans et al. (2017) do: running statistics frozen
  during a fitness call, updated after it from ``NORMALIZE_FRACTION`` of its episodes, kept as
  the landscape's state (as ``mujoco/humanoid.py`` does).
- ``Box`` actions: the policy's outputs y (tanh-squashed by default) mapped affinely onto
  [low, high], a = (high + low) / 2 + (high - low) / 2 y where both bounds are finite, a = y
  where one is infinite; without ``squash``, clipped to [low, high] (as ``ClipAction`` does).
- ``Discrete(n, start)`` actions: start + the argmax of the policy's n outputs.
- Reset seeds: ``episode_seeds(key, P * episodes)[i * episodes + j]`` for episode j of vector i
  of a batch of P (``landscapes.seeds``): a run is reproducible and each generation (its own
  key) sees fresh seeds. Keyed per point (``Landscape.fitness_per_point``, the robustness
  studies), vector i's episodes take ``episode_seeds(keys[i], episodes)``, whatever shares the call.
- A policy whose output turns non-finite ends its episode with a NaN return (the optimizers'
  non-finite policy ranks it last).

Episodes of a batch run in lockstep, one env instance per episode (made once, reused): each
step computes the actions of all running episodes together (row by row: an episode never depends
on its neighbours), then steps each env. A thread pool measured slower on this machine's 2 cores
(gymnasium's step is mostly Python, holding the GIL even for MuJoCo envs), so ``threads``
defaults to 1; results are the same for any thread count.
"""

from __future__ import annotations

import functools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from importlib import metadata

import numpy as np

from sigmascope.landscapes.action_map import ActionMap
from sigmascope.landscapes.base import Landscape, LandscapeError, Parts
from sigmascope.landscapes.gym_episodes import EpisodicGym, make_env
from sigmascope.landscapes.mujoco.dynamics import WorldBatch
from sigmascope.landscapes.mujoco.policy import NormalizedObservations
from sigmascope.landscapes.seeds import episode_seeds, point_seeds
from sigmascope.util.extras import require

NORMALIZE_FRACTION = 0.1  # of a fitness call's episodes (at least one) feed the observation statistics


class GymEpisodes:
    """Batched episodes of one gymnasium env id over many policies (one parameter vector per
    episode): the env instances (one per episode slot, made as needed and kept), the policy,
    the action map and the step limit. One call at a time (a lock): instances are not shared."""

    def __init__(self, env_id: str, probe, policy, actions: ActionMap, episode_steps: int, threads: int):
        self.env_id, self.policy, self.actions, self.episode_steps = env_id, policy, actions, episode_steps
        self.observation_shape, self.observation_size = tuple(probe.observation_space.shape), policy.sizes[0]
        self.mujoco, self.threads = _is_mujoco(probe), threads
        self.pool = ThreadPoolExecutor(threads) if threads > 1 else None  # kept for the landscape's life
        self.envs, self._lock = [probe], threading.Lock()

    def episodes(self, thetas, seeds, normalization=None, keep: int = 0, record: bool = False, worlds=None) -> dict:
        """Episode e of policy ``thetas[e]`` from reset seed ``seeds[e]``: ``returns`` (E,) (NaN
        where the policy's output turned non-finite), ``lengths`` (E,) env steps; ``normalization``
        (mean, std) normalizes what the policy sees; ``sums``: per episode of the first ``keep``,
        the sums of its finite raw observations, of their squares, and their count ((keep, d),
        (keep, d), (keep,)); ``record`` (MuJoCo envs): ``recording``, episode 0's body poses
        [(xpos in m, xquat)] at the reset and after each step, and each step's reward.
        ``worlds`` (MuJoCo envs): episode e in ``worlds[e]`` (``mujoco.dynamics.World``, its
        noise and pushes drawn from ``seeds[e]``): each env steps its world's copy of the model
        for the call, its own model again afterwards."""
        thetas = self.policy.check(thetas)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        if len(seeds) != len(thetas):
            raise LandscapeError(f"{len(thetas)} episodes need {len(thetas)} seeds, got {len(seeds)}")
        with self._lock, np.errstate(invalid="ignore", over="ignore"):
            while len(self.envs) < len(thetas):
                self.envs.append(make_env(self.env_id))
            envs = self.envs[:len(thetas)]
            if worlds is None:
                return _Lockstep(self, envs, thetas, seeds, keep, record).run(normalization)
            if not self.mujoco:
                raise LandscapeError(f"{self.env_id} is no MuJoCo environment: it has no world to perturb")
            own = [env.unwrapped.model for env in envs]
            world = WorldBatch(worlds, seeds, envs[0].unwrapped.dt, self.episode_steps, actions=self.actions.outputs)
            try:
                for env, model in zip(envs, world.models(own[0])):
                    env.unwrapped.model = model  # MujocoEnv steps self.model: the world's copy, for this call
                return _Lockstep(self, envs, thetas, seeds, keep, record, world).run(normalization)
            finally:
                for env, model in zip(envs, own):
                    env.unwrapped.model = model


class _Lockstep:
    """One call of ``GymEpisodes.episodes``: the per-episode arrays, and the loop."""

    def __init__(self, task: GymEpisodes, envs: list, thetas: np.ndarray, seeds: np.ndarray, keep: int, record: bool,
                 world: WorldBatch | None = None):
        count, size = len(thetas), task.observation_size
        self.task, self.envs, self.thetas, self.world = task, envs, thetas, world
        self.observations = np.zeros((count, size))  # raw, float64: what each episode sees next
        shaped = self.observations.reshape(count, *task.observation_shape)
        for e, (env, seed) in enumerate(zip(envs, seeds)):
            shaped[e] = env.reset(seed=int(seed))[0]
        self.shaped = shaped  # observations as the env shapes them (a view)
        self.returns, self.lengths = [0.0] * count, [0] * count
        self.alive, self.broken = np.ones(count, bool), np.zeros(count, bool)
        self.keep = max(0, min(int(keep), count))
        self.sums = (np.zeros((self.keep, size)), np.zeros((self.keep, size)), np.zeros(self.keep))
        self.recording = ([(envs[0].unwrapped.data.xpos.copy(), envs[0].unwrapped.data.xquat.copy())], []) \
            if record and task.mujoco else None

    def run(self, normalization) -> dict:
        from sigmascope.landscapes.mujoco.policy import normalize

        task, policy = self.task, self.task.policy
        active = np.arange(len(self.thetas))  # the rows the policy computes: a superset of the running episodes
        unpacked = policy.unpack(self.thetas)
        threads = task.threads
        while True:
            running = self.alive[active]
            if not running.any():
                break
            if 2 * running.sum() <= len(active):  # most rows finished: compute only the running ones
                active = active[running]
                unpacked, running = policy.unpack(self.thetas[active]), running[running]
            self._add_observations()
            seen = self.observations[active] if self.world is None else self.world.observe(self.observations)[active]
            outputs = policy.act(unpacked, seen if normalization is None else normalize(seen, *normalization))
            stepping, outputs = active[running], outputs[running]
            finite = np.all(np.isfinite(outputs), axis=1)
            if not finite.all():
                self.broken[stepping[~finite]], self.alive[stepping[~finite]] = True, False
                stepping, outputs = stepping[finite], outputs[finite]
            actions = task.actions(outputs) if self.world is None else self._world_actions(stepping, outputs)
            if task.pool is None:
                self._step(stepping.tolist(), actions)
            else:  # thread k steps every k-th episode
                list(task.pool.map(self._step, [stepping[k::threads].tolist() for k in range(threads)],
                                   [actions[k::threads] for k in range(threads)]))
        returns = np.where(self.broken, np.nan, np.asarray(self.returns))
        return {"returns": returns, "lengths": np.asarray(self.lengths), "sums": self.sums,
                "recording": self.recording}

    def _step(self, episodes: list, actions: list) -> None:
        """One env step of each of ``episodes`` with its action. One Python iteration per
        episode, its work bound to locals; threads step disjoint episodes."""
        envs, shaped, returns, lengths, alive = self.envs, self.shaped, self.returns, self.lengths, self.alive
        limit, recording, first = self.task.episode_steps, self.recording, envs[0].unwrapped
        for e, action in zip(episodes, actions):
            observation, reward, terminated, truncated, _ = envs[e].step(action)
            shaped[e] = observation
            returns[e] += float(reward)
            lengths[e] += 1
            if terminated or truncated or lengths[e] >= limit:
                alive[e] = False
            if recording is not None and e == 0:
                recording[0].append((first.data.xpos.copy(), first.data.xquat.copy()))
                recording[1].append(float(reward))

    def _world_actions(self, stepping: np.ndarray, outputs: np.ndarray) -> list:
        """The actions of the ``stepping`` episodes in their worlds: each world's action noise
        (action units, then clipped to the space's bounds) and delay; the pushes of this step
        set on each env's root body. Every running episode steps every time, so the worlds'
        step count is each episode's."""
        world, mapped = self.world, self.task.actions
        world.push_bodies([env.unwrapped.data for env in self.envs], world.steps_taken)
        world.steps_taken += 1
        actions = np.zeros((len(self.envs), mapped.outputs))
        actions[stepping] = np.asarray(mapped(outputs), dtype=float).reshape(len(stepping), -1)
        actions = world.delay.apply(np.clip(world.perturb_actions(actions), mapped.low, mapped.high))
        return list(actions[stepping].reshape(len(stepping), *mapped.shape))

    def _add_observations(self) -> None:
        """Add the current observation of each kept episode still running (finite ones only)."""
        keep = self.keep
        if keep:
            rows = self.alive[:keep] & np.all(np.isfinite(self.observations[:keep]), axis=1)
            self.sums[0][rows] += self.observations[:keep][rows]
            self.sums[1][rows] += self.observations[:keep][rows] ** 2
            self.sums[2][rows] += 1


class _GymLandscape(EpisodicGym):
    """The landscape's functions over one ``GymEpisodes`` and one observation normalizer (None
    without normalization), which is its state; ``learning``: each fitness call updates the
    normalizer afterwards (a landscape frozen at a record's state does not)."""

    def __init__(self, task: GymEpisodes, normalizer, learning: bool, episodes: int, name: str, rebuild):
        self.task, self.policy, self.normalizer, self.episode_count = task, task.policy, normalizer, episodes
        self.learns = learning and normalizer is not None
        self.name, self.rebuild = name, rebuild

    def _normalization(self):
        return self.normalizer.frozen() if self.normalizer is not None else None

    # A batch in parts (Parts; the Ray backend's workers evaluate some each): seeds and frozen
    # statistics come from the whole batch, each part returns its kept episodes' observation sums.
    def begin(self, key, size: int) -> dict:
        count = size * self.episode_count
        return {"seeds": episode_seeds(key, count), "normalization": self._normalization(),
                "keep": max(1, round(NORMALIZE_FRACTION * count)) if self.learns else 0}

    def evaluate(self, context: dict, thetas, first: int):
        """Mean returns (m,) of parameter vectors ``first .. first + m - 1`` of the batch, and
        their kept episodes' observation sums (None if none is kept)."""
        k = self.episode_count
        thetas = np.asarray(thetas, dtype=float).reshape(-1, self.policy.size)
        seeds = context["seeds"][first * k:(first + len(thetas)) * k]
        keep = max(0, min(len(thetas) * k, context["keep"] - first * k))
        result = self.task.episodes(np.repeat(thetas, k, axis=0), seeds, context["normalization"], keep=keep)
        return result["returns"].reshape(-1, k).mean(axis=1), (result["sums"] if keep else None)

    def finish(self, context: dict, extras: list) -> None:
        extras = [extra for extra in extras if extra is not None]
        if self.learns and extras:
            self.normalizer.include_sums(*(np.concatenate([e[i] for e in extras]).sum(axis=0) for i in range(3)))

    def parts(self) -> Parts:
        return Parts(self.begin, self.evaluate, self.finish)

    def fitness_per_key(self, thetas, keys) -> np.ndarray:
        """Mean returns (P,) of ``thetas`` (P, n), vector p's episodes seeded from ``keys[p]``
        alone (``KeyedPerPoint``), under the frozen statistics, which it never updates."""
        context = {"seeds": point_seeds(keys, self.episode_count), "normalization": self._normalization(), "keep": 0}
        return self.evaluate(context, thetas, 0)[0]

    def fitness(self, thetas, key=None):
        """Mean episode returns of ``thetas`` (..., n), shape (...): the batch as one part."""
        thetas = np.asarray(thetas, dtype=float)
        context = self.begin(key, math.prod(thetas.shape[:-1]))
        returns, extra = self.evaluate(context, thetas.reshape(-1, self.policy.size), 0)
        self.finish(context, [extra])
        return returns.reshape(thetas.shape[:-1])

    def _copy(self, normalizer, learning: bool) -> Landscape:
        return type(self)(self.task, normalizer, learning, self.episode_count, self.name, self.rebuild).landscape()

    def landscape(self) -> Landscape:
        task, policy = self.task, self.policy
        return Landscape(
            name=self.name, description=_description(self), dimension=policy.size,
            start=tuple(policy.initial(seed=0)), fitness_fn=self.fitness, deterministic=False, pure_jax=False,
            tags=frozenset({"gymnasium"} | ({"mujoco"} if task.mujoco else set())),
            constants=_constants(self), task=self, rebuild=self.rebuild)


class _NormalizedGym(NormalizedObservations, _GymLandscape):
    """With observation normalization: a ``Stateful`` task whose state is the normalizer's
    running statistics (Salimans et al. 2017)."""

    @property
    def observation_size(self) -> int:
        return self.task.observation_size

    def with_statistics(self, normalizer) -> Landscape:
        return self._copy(normalizer, False)


class _Replaying:
    """A MuJoCo env's task: ``replay`` records one episode for viewers (``Landscape.rollout``),
    ``world_returns`` evaluates policies in other worlds (``robustness.dynamics``)."""

    def world_returns(self, thetas, worlds, seeds) -> np.ndarray:
        """Return of policy ``thetas[i]`` in ``worlds[i]`` from reset seed ``seeds[i]`` (P,)."""
        return self.task.episodes(thetas, seeds, self._normalization(), worlds=worlds)["returns"]

    def replay(self, theta, seed: int = 0, world=None) -> dict:
        from sigmascope.landscapes.mujoco import bodies

        poses, rewards = self.task.episodes(np.asarray(theta, float)[None], [seed], self._normalization(),
                                            record=True, worlds=None if world is None else [world])["recording"]
        env = self.task.envs[0].unwrapped  # the env that ran it
        xpos, xquat = (np.asarray(frames) for frames in zip(*poses))
        return bodies.rollout(env.model, env.dt, xpos, xquat, rewards)


class _ReplayingGym(_Replaying, _GymLandscape):
    pass


class _ReplayingNormalizedGym(_Replaying, _NormalizedGym):
    pass


def _description(landscape: _GymLandscape) -> str:
    task, hidden, k = landscape.task, landscape.policy.sizes[1:-1], landscape.episode_count
    actions = "argmax" if task.actions.discrete else "tanh-squashed" if task.actions.squash else "clipped"
    episodes = f"mean return of {k} episodes" if k > 1 else "return"
    return (f"gymnasium {task.env_id}, {episodes} of at most {task.episode_steps} steps, "
            f"{'MLP ' + '-'.join(map(str, hidden)) if hidden else 'linear'} policy, {actions} actions"
            f"{', observation normalization' if landscape.normalizer is not None else ''}")


def _is_mujoco(env) -> bool:
    """Whether ``env`` is one of gymnasium's MuJoCo environments (classic control needs no mujoco)."""
    import gymnasium

    try:
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
    except (ImportError, gymnasium.error.Error):  # mujoco absent: nothing made is a MuJoCo env
        return False
    return isinstance(env.unwrapped, MujocoEnv)


def _constants(landscape: _GymLandscape) -> dict:
    """Everything that decides the fitness, for records to be checked against (the registry)."""
    import gymnasium

    task, policy, normalized = landscape.task, landscape.policy, landscape.normalizer is not None
    return {
        "env_id": task.env_id, "gymnasium_version": gymnasium.__version__,
        **({"mujoco_version": metadata.version("mujoco")} if task.mujoco else {}),
        "observation_shape": list(task.observation_shape), "policy_sizes": list(policy.sizes),
        "layers": policy.layers, "hidden_activation": "tanh", "squash": policy.squash,
        "episode_steps": task.episode_steps, "episodes": landscape.episode_count,
        "fitness": "mean over episodes of the undiscounted return", "non_finite_output": "episode return NaN",
        "reset_seeds": "episode_seeds(key, P * episodes)[i * episodes + j]", "observation_normalization": normalized,
        **({"normalize_fraction": NORMALIZE_FRACTION} if normalized else {}),
        "action_mapping": task.actions.constants(),
    }


def _spec(env_id: str):
    """The registered spec of ``env_id`` (``module:`` ids import their module first, as
    ``gymnasium.make`` does, looked for in the app folder first: ``trusted.import_user_module``),
    or a one-line ``LandscapeError`` naming it."""
    import gymnasium

    from sigmascope.landscapes.trusted import import_user_module

    module, _, registered = env_id.rpartition(":")
    try:
        if module:
            import_user_module(module, f"gym:{env_id}")
        return gymnasium.spec(registered)
    except (gymnasium.error.Error, ImportError) as error:
        reason = (str(error).splitlines() or [type(error).__name__])[0]
        raise LandscapeError(f"unknown gymnasium environment {env_id!r}: {reason}") from None


def make(env_id: str, hidden=(), episode_steps: int | None = None, episodes: int = 1,
         normalize_observations: bool = False, squash: bool = True, threads: int | None = None,
         name: str | None = None) -> Landscape:
    """The gymnasium environment ``env_id`` as a landscape over a policy's parameters, fitness =
    mean undiscounted return over ``episodes`` episodes of at most ``episode_steps`` steps
    (default: the env's ``max_episode_steps``); maximized. ``hidden`` () is a linear policy,
    else the widths of tanh hidden layers; ``squash``: tanh on the outputs of a Box-action
    policy; ``threads``: how many threads step the episodes (default 1, or SIGMASCOPE_THREADS);
    ``name`` defaults to ``gym:<env_id>``. The start point is the policy's ``initial(seed=0)``."""
    require("gym")  # gymnasium; a MuJoCo environment without [mujoco] says so when it is made
    import gymnasium

    from sigmascope.landscapes.mujoco.policy import ObservationNormalizer, Policy

    spec = _spec(env_id)
    try:
        probe = make_env(env_id)
    except (gymnasium.error.Error, ImportError) as error:
        raise LandscapeError(f"gymnasium environment {env_id!r} cannot be made: {str(error).splitlines()[0]}") from None
    space = probe.observation_space
    if not isinstance(space, gymnasium.spaces.Box):
        raise LandscapeError(f"{env_id} observes a {type(space).__name__} space ({space}); a gymnasium landscape "
                             "needs a Box observation space")
    steps = spec.max_episode_steps if episode_steps is None else episode_steps
    for what, value in (("episode_steps", steps), ("episodes", episodes), ("threads", threads or 1)):
        if not isinstance(value, int) or value < 1:
            raise LandscapeError(f"{env_id}: {what} must be an integer >= 1, got {value!r}")
    actions = ActionMap(probe.action_space, squash)
    policy = Policy((int(np.prod(space.shape, dtype=np.int64)), *tuple(hidden), actions.outputs), squash=actions.squash)
    rebuild = functools.partial(make, env_id, tuple(hidden), episode_steps, episodes, normalize_observations, squash,
                                threads, name)
    threads = threads or int(os.environ.get("SIGMASCOPE_THREADS", 0)) or 1  # a Ray actor sets it to 1
    task = GymEpisodes(env_id, probe, policy, actions, steps, threads)
    normalizer = ObservationNormalizer(policy.sizes[0]) if normalize_observations else None
    kind = ((_ReplayingNormalizedGym, _ReplayingGym) if task.mujoco else (_NormalizedGym, _GymLandscape))[
        not normalize_observations]
    return kind(task, normalizer, True, episodes, name or f"gym:{env_id}", rebuild).landscape()
