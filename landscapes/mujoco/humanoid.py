"""Humanoid locomotion (Lehman et al. 2018, section 4; Salimans et al. 2017) on the humanoid
model shipped in the ``gymnasium`` package's MuJoCo assets, with exactly Humanoid-v5's
observation, reward, termination and reset noise, so that returns compare with everyone's.

Humanoid-v5, as gymnasium 1.x implements it (and as the parity test checks, return for return):

- reset: MuJoCo's reset, then qpos = qpos0 + U(-0.01, 0.01)^nq and qvel = U(-0.01, 0.01)^nv,
  drawn in that order from ``numpy.random.default_rng(seed)`` (gymnasium's ``reset(seed=...)``
  generator), then ``mj_forward``;
- observation (348 numbers): qpos[2:], qvel, cinert[1:], cvel[1:], qfrc_actuator[6:],
  cfrc_ext[1:];
- step: ctrl = action (MuJoCo clamps to the model's +-0.4 when it applies it), 5 physics steps of
  0.003 s (an env step is 0.015 s), then ``mj_rnePostConstraint`` so cfrc_ext is current;
- reward: 1.25 x the forward velocity of the centre of mass (over the env step) + 5 if healthy
  - 0.1 sum(ctrl^2) - min(5e-7 sum(cfrc_ext^2), 10); healthy means 1 < z of the torso < 2;
- the episode ends when unhealthy, or after 1000 env steps (gymnasium's TimeLimit).

Populations run as batched episodes: actions of every policy are computed together (row by row,
so a policy's actions never depend on its neighbours), then each environment's physics steps
in a pool of threads (MuJoCo's bindings release the GIL while it steps), so episodes are the
same whatever the thread count. An episode whose state turns non-finite or that triggers
MuJoCo's bad-acceleration warning is flagged and given ``WORST_FITNESS``.

``make`` turns the task into a landscape (registered as ``humanoid`` and ``humanoid-200``):
fitness = return, reset noise drawn from the evaluation key, observations normalized with
Salimans et al.'s running statistics, which are the landscape's state and travel with the run
record (``landscapes.for_record``).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from sigmascope.landscapes.base import Landscape, Parts
from sigmascope.landscapes.mujoco import bodies
from sigmascope.landscapes.mujoco.dynamics import World, WorldBatch
from sigmascope.landscapes.mujoco.humanoid_episodes import EpisodicHumanoid
from sigmascope.landscapes.mujoco.policy import (
    NormalizedObservations,
    ObservationNormalizer,
    Policy,
    PolicyError,
    normalize,
)
from sigmascope.landscapes.seeds import point_seeds, word_seeds
from sigmascope.util.extras import require

FRAME_SKIP = 5
EPISODE_STEPS = 1000
FORWARD_WEIGHT, CONTROL_WEIGHT, CONTACT_WEIGHT, CONTACT_MAX = 1.25, 0.1, 5e-7, 10.0
HEALTHY_REWARD, HEALTHY_Z = 5.0, (1.0, 2.0)
RESET_NOISE = 1e-2
OBSERVATIONS, ACTIONS = 348, 17
WORST_FITNESS = -1000.0  # unstable physics: below any return a finished episode can have in practice


def model_path() -> str:
    """gymnasium's humanoid.xml (the model Humanoid-v5 loads)."""
    require("mujoco")
    import gymnasium

    return os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "humanoid.xml")


@dataclass
class Episodes:
    returns: np.ndarray  # (P,) sum of rewards (WORST_FITNESS where unstable)
    lengths: np.ndarray  # (P,) env steps taken
    unstable: np.ndarray  # (P,) bool
    # Of the first ``keep`` episodes, for the normalizer: per episode the sum of its finite
    # observations, of their squares, and how many there were ((keep, 348), (keep, 348), (keep,)).
    observation_sums: np.ndarray | None = None
    observation_squares: np.ndarray | None = None
    observation_counts: np.ndarray | None = None
    recording: dict | None = None  # per env step of episode 0: qpos, xpos, xquat, action, reward


class _Views:
    """The arrays of one MjData that an env step reads and writes (views, no copies);
    ``observed`` is Humanoid-v5's observation, in its order."""

    def __init__(self, data):
        self.ctrl, self.qpos, self.qacc = data.ctrl, data.qpos, data.qacc
        self.xipos_x = data.xipos[:, 0]
        self.contact = data.cfrc_ext.reshape(-1)
        self.observed = (data.qpos[2:], data.qvel, data.cinert[1:].reshape(-1), data.cvel[1:].reshape(-1),
                         data.qfrc_actuator[6:], data.cfrc_ext[1:].reshape(-1))


class _EpisodeBatch:
    """The physics and bookkeeping of one call of ``HumanoidTask.episodes``: an MjData per
    episode, reset from its seed, with its views, and per-episode (P,) arrays updated in
    place. Threads step disjoint sets of episodes, so each writes only its own rows."""

    def __init__(self, task: HumanoidTask, seeds: np.ndarray, worlds=None):
        import mujoco

        count = len(seeds)
        self.episode_steps = task.episode_steps
        self.step_time = task.model.opt.timestep * FRAME_SKIP  # s per env step
        # Each episode's world (dynamics.World; by default the nominal one), its model among them.
        self.world = WorldBatch(worlds or [World()] * count, seeds, self.step_time, task.episode_steps, actions=ACTIONS)
        self.models = self.world.models(task.model)
        self.datas = [mujoco.MjData(model) for model in self.models]
        for data, seed, model in zip(self.datas, seeds, self.models):
            task.reset(data, int(seed), model)
        self.views = [_Views(data) for data in self.datas]  # made once: MuJoCo's buffers do not move
        self.observations = np.stack([np.concatenate(view.observed) for view in self.views])  # (P, 348)
        self.returns, self.lengths = np.zeros(count), np.zeros(count, dtype=np.int64)
        self.alive, self.unstable = np.ones(count, bool), np.zeros(count, bool)
        self.rewards = np.zeros(count)  # of the env step being taken
        self.body_mass, self.total_mass = task.model.body_mass, task.total_mass  # (bodies,) kg, kg
        self.steps_taken = 0
        self._mj_step, self._mj_rne_post_constraint = mujoco.mj_step, mujoco.mj_rnePostConstraint
        self._bad_acceleration = mujoco.mjtWarning.mjWARN_BADQACC
        self._reset = task.reset

    def restart(self, i: int, seed: int) -> None:
        """A new episode in slot i from reset seed ``seed`` (for the policy-gradient rollouts)."""
        self._reset(self.datas[i], seed, self.models[i])  # MuJoCo's reset clears the previous episode's warnings too
        np.concatenate(self.views[i].observed, out=self.observations[i])
        self.returns[i], self.lengths[i], self.alive[i], self.unstable[i] = 0.0, 0, True, False

    def end_broken(self, actions: np.ndarray) -> None:
        """End, as unstable, the running episodes whose policy gave a non-finite action."""
        broken = self.alive & ~np.all(np.isfinite(actions), axis=1)
        self.unstable |= broken
        self.alive &= ~broken

    def advance(self, indices, actions: np.ndarray) -> None:
        """One env step (``FRAME_SKIP`` physics steps) of the running episodes among ``indices``
        with their rows of ``actions``: the step's reward into ``rewards``, the next observation
        into ``observations``, and the episode's end (unstable, unhealthy, or out of time).

        One Python iteration per episode per env step: everything it needs is bound to locals
        first, and the physics is MuJoCo's (which releases the GIL), so threads overlap."""
        models, datas, views, episode_steps = self.models, self.datas, self.views, self.episode_steps
        alive, unstable, lengths, rewards = self.alive, self.unstable, self.lengths, self.rewards
        observations, body_mass, total_mass = self.observations, self.body_mass, self.total_mass
        step_time = self.step_time
        mj_step, mj_rne_post_constraint, bad = self._mj_step, self._mj_rne_post_constraint, self._bad_acceleration
        for i in indices:
            if not alive[i]:
                continue
            data, view = datas[i], views[i]
            before = body_mass @ view.xipos_x / total_mass  # x of the centre of mass, m
            view.ctrl[:] = actions[i]
            mj_step(models[i], data, nstep=FRAME_SKIP)
            mj_rne_post_constraint(models[i], data)  # cfrc_ext, for the contact cost and the observation
            after = body_mass @ view.xipos_x / total_mass
            if data.warning[bad].number > 0 or not math.isfinite(float(view.qacc.sum())):
                unstable[i], alive[i] = True, False
                continue
            healthy = HEALTHY_Z[0] < view.qpos[2] < HEALTHY_Z[1]
            contact = min(CONTACT_WEIGHT * float(view.contact @ view.contact), CONTACT_MAX)
            rewards[i] = (FORWARD_WEIGHT * (after - before) / step_time + HEALTHY_REWARD * healthy
                          - CONTROL_WEIGHT * float(view.ctrl @ view.ctrl) - contact)
            np.concatenate(view.observed, out=observations[i])
            lengths[i] += 1
            if not healthy or lengths[i] >= episode_steps:
                alive[i] = False

    def world_actions(self, actions: np.ndarray) -> np.ndarray:
        """The actions that act in the coming env step (each world's action noise and delay),
        its pushes set on the torsos (the policy-gradient rollouts, which restart slots at other
        times, run in the nominal world)."""
        self.world.push_bodies(self.datas, self.steps_taken)
        self.steps_taken += 1
        return self.world.delay.apply(self.world.perturb_actions(actions))

    def add_rewards(self, stepping: np.ndarray) -> None:
        """Add the env step's rewards of the episodes that took it (``stepping``) and stayed stable."""
        self.returns += np.where(stepping & ~self.unstable, self.rewards, 0.0)

    def final_returns(self) -> np.ndarray:
        return np.where(self.unstable, WORST_FITNESS, self.returns)


class _ObservationSums:
    """Per episode, of the first ``keep`` episodes: the sums of its finite raw observations,
    of their squares, and how many there were ((keep, 348), (keep, 348), (keep,)), for the
    normalizer's statistics. Each row depends on its own episode only."""

    def __init__(self, keep: int):
        self.keep = keep
        self.totals, self.squares = np.zeros((keep, OBSERVATIONS)), np.zeros((keep, OBSERVATIONS))
        self.counts = np.zeros(keep)

    def add(self, observations: np.ndarray, alive: np.ndarray) -> None:
        """Add the current observation of each kept episode that is still running."""
        keep = self.keep
        if not keep:
            return
        rows = alive[:keep] & np.all(np.isfinite(observations[:keep]), axis=1)
        self.totals[rows] += observations[:keep][rows]
        self.squares[rows] += observations[:keep][rows] ** 2
        self.counts[rows] += 1


class HumanoidTask:
    """Batched Humanoid-v5 episodes of many policies."""

    def __init__(self, policy: Policy | None = None, episode_steps: int = EPISODE_STEPS, threads: int | None = None):
        require("mujoco")
        import mujoco

        self.policy = policy or Policy.linear(OBSERVATIONS, ACTIONS)
        if self.policy.sizes[0] != OBSERVATIONS or self.policy.sizes[-1] != ACTIONS:
            raise PolicyError(f"the humanoid's policy maps {OBSERVATIONS} observations to {ACTIONS} actions")
        self.episode_steps = episode_steps
        # SIGMASCOPE_THREADS: a Ray actor, which is one CPU, sets it to 1.
        self.threads = threads or int(os.environ.get("SIGMASCOPE_THREADS", "0")) or min(2, os.cpu_count() or 1)
        self.model = mujoco.MjModel.from_xml_path(model_path())
        self.total_mass = float(self.model.body_mass.sum())

    def reset(self, data, seed: int, model=None) -> None:
        """Humanoid-v5's reset of ``data`` from ``seed`` in ``model`` (a world's copy; default the task's)."""
        import mujoco

        model = model if model is not None else self.model
        mujoco.mj_resetData(model, data)
        rng = np.random.default_rng(seed)
        data.qpos[:] = model.qpos0 + rng.uniform(-RESET_NOISE, RESET_NOISE, model.nq)
        data.qvel[:] = rng.uniform(-RESET_NOISE, RESET_NOISE, model.nv)
        mujoco.mj_forward(model, data)

    def episodes(self, thetas, seeds, normalization: tuple[np.ndarray, np.ndarray] | None = None,
                 keep: int = 0, record: bool = False, worlds=None) -> Episodes:
        """One episode per policy, policy i from reset seed ``seeds[i]``. ``normalization``
        (mean, std) normalizes what the policy sees (Salimans et al. 2017; frozen for the
        call); the first ``keep`` episodes sum their raw observations, step by step, for
        updating the statistics afterwards (each episode's sums depend on that episode only,
        so a batch evaluated in parts sums to the same numbers). ``record``: episode 0's
        trajectory (``Episodes.recording``). ``worlds``: episode i in ``worlds[i]``
        (``dynamics.World``; its noise and pushes drawn from ``seeds[i]`` too)."""
        thetas = self.policy.check(thetas)
        count = len(thetas)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        if len(seeds) != count:
            raise ValueError(f"{count} policies need {count} seeds, got {len(seeds)}")
        batch = _EpisodeBatch(self, seeds, worlds)
        unpacked = self.policy.unpack(thetas)
        sums = _ObservationSums(min(int(keep), count))
        recorder = bodies.Recorder(batch.datas[0]) if record else None
        # Thread k steps episodes k, k + threads, ...: a fixed split, so results never depend on timing.
        chunks = [np.arange(k, count, self.threads) for k in range(self.threads)]
        with ThreadPoolExecutor(self.threads) as pool, np.errstate(invalid="ignore", over="ignore"):
            while batch.alive.any():
                sums.add(batch.observations, batch.alive)
                seen = batch.observations if normalization is None else normalize(batch.observations, *normalization)
                actions = self.policy.act(unpacked, batch.world.observe(seen))
                batch.end_broken(actions)
                actions = batch.world_actions(actions)
                stepping = batch.alive.copy()
                batch.rewards[:] = 0.0
                list(pool.map(batch.advance, chunks, [actions] * len(chunks)))
                batch.add_rewards(stepping)
                if recorder is not None and stepping[0]:
                    recorder.add(batch.datas[0], actions[0], batch.rewards[0])
        recording = recorder.arrays(batch.step_time) if recorder is not None else None
        return Episodes(batch.final_returns(), batch.lengths, batch.unstable, sums.totals, sums.squares, sums.counts,
                        recording)


NORMALIZE_FRACTION = 0.1  # of a generation's episodes (at least one) feed the observation statistics


class _HumanoidLandscape(EpisodicHumanoid):
    """The humanoid landscape's functions over one task and one observation normalizer (None
    without normalization), which is the landscape's state. ``learning``: each fitness call
    updates the normalizer afterwards (a landscape frozen at a record's state does not)."""

    episode_batch, worst_fitness = _EpisodeBatch, WORST_FITNESS  # what its Episodic slots step

    def __init__(self, task: HumanoidTask, normalizer: ObservationNormalizer | None, learning: bool, name: str,
                 hidden: tuple[int, ...], normalize_observations: bool):
        self.task, self.policy, self.normalizer = task, task.policy, normalizer
        self.learns = learning and normalizer is not None
        self.name, self.hidden, self.normalize_observations = name, hidden, normalize_observations

    def _normalization(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self.normalizer.frozen() if self.normalizer is not None else None

    # A generation in parts (Parts; the Ray backend's workers evaluate some each): the reset
    # seeds and the frozen statistics come from the whole batch, each part returns its
    # episodes' observation sums, and they are added in batch order.
    def begin(self, key, size: int) -> dict:
        return {"base_seeds": word_seeds(key, size),
                "normalization": self._normalization(),
                "keep": max(1, round(NORMALIZE_FRACTION * size)) if self.learns else 0}

    def evaluate(self, context: dict, thetas, first: int):
        thetas = np.asarray(thetas, dtype=float).reshape(-1, self.policy.size)
        seeds = context["base_seeds"][first:first + len(thetas)]
        keep = max(0, min(len(thetas), context["keep"] - first))
        episodes = self.task.episodes(thetas, seeds, context["normalization"], keep=keep)
        extra = (episodes.observation_sums, episodes.observation_squares, episodes.observation_counts) if keep else None
        return episodes.returns, extra

    def finish(self, context: dict, extras: list) -> None:
        extras = [extra for extra in extras if extra is not None]
        if self.learns and extras:
            self.normalizer.include_sums(np.concatenate([e[0] for e in extras]).sum(axis=0),
                                         np.concatenate([e[1] for e in extras]).sum(axis=0),
                                         float(np.concatenate([e[2] for e in extras]).sum()))

    def parts(self) -> Parts:
        return Parts(self.begin, self.evaluate, self.finish)

    def fitness_per_key(self, thetas, keys) -> np.ndarray:
        """Returns (P,) of ``thetas`` (P, n), episode p's reset noise from ``keys[p]`` alone
        (``KeyedPerPoint``), under the frozen statistics, which it never updates."""
        return self.evaluate({"base_seeds": point_seeds(keys), "normalization": self._normalization(), "keep": 0},
                             thetas, 0)[0]

    def fitness(self, thetas, key=None):
        """Episode returns of ``thetas`` (..., n): the whole batch as one part."""
        thetas = np.asarray(thetas, dtype=float)
        flat = thetas.reshape(-1, self.policy.size)
        context = self.begin(key, len(flat))
        returns, extra = self.evaluate(context, flat, 0)
        self.finish(context, [extra])
        return returns.reshape(thetas.shape[:-1])

    def world_returns(self, thetas, worlds, seeds) -> np.ndarray:
        """Returns of policy ``thetas[i]`` (P, n) in ``worlds[i]`` (``dynamics.World``) from reset
        seed ``seeds[i]`` (which also draws its noise and pushes), under the frozen statistics."""
        return self.task.episodes(thetas, seeds, self._normalization(), worlds=worlds).returns

    def replay(self, theta, seed: int = 0, world=None) -> dict:
        recording = self.task.episodes(theta[None], np.array([seed], dtype=np.int64), self._normalization(),
                                       record=True, worlds=None if world is None else [world]).recording
        return bodies.rollout(self.task.model, recording["dt"], recording["xpos"], recording["xquat"],
                              recording["reward"])

    def description(self) -> str:
        return (f"Humanoid-v5 (gymnasium's model, return for return), {self.task.episode_steps} steps, "
                f"{'linear' if not self.hidden else 'MLP ' + '-'.join(map(str, self.hidden))} policy"
                f"{', observation normalization' if self.normalize_observations else ''}")

    def constants(self) -> dict:
        return {
            "policy_sizes": list(self.policy.sizes),
            "layers": self.policy.layers,
            "episode_steps": self.task.episode_steps,
            "frame_skip": FRAME_SKIP,
            "observation_normalization": self.normalize_observations,
            "normalize_fraction": NORMALIZE_FRACTION,
            "worst_fitness": WORST_FITNESS,
            "reward": "1.25 forward velocity + 5 healthy - 0.1 |action|^2 - min(5e-7 |cfrc_ext|^2, 10)",
        }

    def landscape(self) -> Landscape:
        return Landscape(
            name=self.name, description=self.description(), dimension=self.policy.size,
            start=tuple(np.zeros(self.policy.size)), fitness_fn=self.fitness, deterministic=False, pure_jax=False,
            constants=self.constants(), task=self,
        )


class _NormalizedHumanoid(NormalizedObservations, _HumanoidLandscape):
    """The humanoid with observation normalization: a ``Stateful`` task, whose state is the
    normalizer's running statistics."""

    observation_size = OBSERVATIONS

    def with_statistics(self, normalizer: ObservationNormalizer) -> Landscape:
        return _NormalizedHumanoid(self.task, normalizer, False, self.name, self.hidden,
                                   self.normalize_observations).landscape()


def make(hidden: tuple[int, ...] = (), episode_steps: int = EPISODE_STEPS, name: str = "humanoid",
         normalize_observations: bool = True, threads: int | None = None) -> Landscape:
    """Humanoid-v5 over a policy's parameters, fitness = episode return (maximized).

    ``hidden`` () is a linear policy (348 x 17 + 17 = 5933 parameters); Salimans et al. use
    (256, 256). With ``normalize_observations`` (Salimans et al. 2017) the policy sees observations
    normalized by running statistics, frozen during each call of the fitness (one generation:
    mean and candidates) and updated after it from ``NORMALIZE_FRACTION`` of its episodes. The
    statistics are the landscape's state: the runner keeps it in the run record and
    ``landscapes.for_record`` restores it, frozen, for studies of the solutions."""
    policy = Policy.mlp(OBSERVATIONS, hidden, ACTIONS) if hidden else Policy.linear(OBSERVATIONS, ACTIONS)
    task = HumanoidTask(policy, episode_steps, threads)
    if not normalize_observations:
        return _HumanoidLandscape(task, None, True, name, hidden, normalize_observations).landscape()
    return _NormalizedHumanoid(task, ObservationNormalizer(OBSERVATIONS), True, name, hidden,
                               normalize_observations).landscape()
