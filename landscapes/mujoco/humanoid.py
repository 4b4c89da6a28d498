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

from sigmascope.extras import require
from sigmascope.landscapes.base import Landscape, Parts
from sigmascope.landscapes.mujoco import bodies
from sigmascope.landscapes.mujoco.policy import ObservationNormalizer, Policy, PolicyError, normalize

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

    def reset(self, data, seed: int) -> None:
        import mujoco

        mujoco.mj_resetData(self.model, data)
        rng = np.random.default_rng(seed)
        data.qpos[:] = self.model.qpos0 + rng.uniform(-RESET_NOISE, RESET_NOISE, self.model.nq)
        data.qvel[:] = rng.uniform(-RESET_NOISE, RESET_NOISE, self.model.nv)
        mujoco.mj_forward(self.model, data)

    def episodes(self, thetas, seeds, normalization: tuple[np.ndarray, np.ndarray] | None = None,
                 keep: int = 0, record: bool = False) -> Episodes:
        """One episode per policy, policy i from reset seed ``seeds[i]``. ``normalization``
        (mean, std) normalizes what the policy sees (Salimans et al. 2017; frozen for the
        call); the first ``keep`` episodes sum their raw observations, step by step, for
        updating the statistics afterwards (each episode's sums depend on that episode only,
        so a batch evaluated in parts sums to the same numbers)."""
        import mujoco

        thetas = self.policy.check(thetas)
        count = len(thetas)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        if len(seeds) != count:
            raise ValueError(f"{count} policies need {count} seeds, got {len(seeds)}")
        datas = [mujoco.MjData(self.model) for _ in range(count)]
        for data, seed in zip(datas, seeds):
            self.reset(data, int(seed))
        unpacked = self.policy.unpack(thetas)
        returns, lengths = np.zeros(count), np.zeros(count, dtype=np.int64)
        alive, unstable = np.ones(count, bool), np.zeros(count, bool)
        rewards = np.zeros(count)
        keep = min(int(keep), count)
        sums, squares = np.zeros((keep, OBSERVATIONS)), np.zeros((keep, OBSERVATIONS))
        seen_steps = np.zeros(keep)
        recording = {"qpos": [datas[0].qpos.copy()], "xpos": [datas[0].xpos.copy()],
                     "xquat": [datas[0].xquat.copy()], "action": [], "reward": []} if record else None
        bad = mujoco.mjtWarning.mjWARN_BADQACC
        chunks = [np.arange(k, count, self.threads) for k in range(self.threads)]

        # Views into each MjData, made once (MuJoCo's buffers do not move).
        views = [_Views(data) for data in datas]
        observations = np.stack([np.concatenate(view.observed) for view in views])
        body_mass, step_time, model = self.model.body_mass, self.model.opt.timestep * FRAME_SKIP, self.model

        def advance(indices, actions):
            for i in indices:
                if not alive[i]:
                    continue
                data, view = datas[i], views[i]
                before = body_mass @ view.xipos_x / self.total_mass
                view.ctrl[:] = actions[i]
                mujoco.mj_step(model, data, nstep=FRAME_SKIP)
                mujoco.mj_rnePostConstraint(model, data)
                after = body_mass @ view.xipos_x / self.total_mass
                if data.warning[bad].number > 0 or not math.isfinite(float(view.qacc.sum())):
                    unstable[i], alive[i] = True, False
                    continue
                healthy = HEALTHY_Z[0] < view.qpos[2] < HEALTHY_Z[1]
                contact = min(CONTACT_WEIGHT * float(view.contact @ view.contact), CONTACT_MAX)
                rewards[i] = (FORWARD_WEIGHT * (after - before) / step_time + HEALTHY_REWARD * healthy
                              - CONTROL_WEIGHT * float(view.ctrl @ view.ctrl) - contact)
                np.concatenate(view.observed, out=observations[i])
                lengths[i] += 1
                if not healthy or lengths[i] >= self.episode_steps:
                    alive[i] = False

        with ThreadPoolExecutor(self.threads) as pool, np.errstate(invalid="ignore", over="ignore"):
            while alive.any():
                if keep:
                    rows = alive[:keep] & np.all(np.isfinite(observations[:keep]), axis=1)
                    sums[rows] += observations[:keep][rows]
                    squares[rows] += observations[:keep][rows] ** 2
                    seen_steps[rows] += 1
                seen = observations if normalization is None else normalize(observations, *normalization)
                actions = self.policy.act(unpacked, seen)
                broken = alive & ~np.all(np.isfinite(actions), axis=1)
                unstable |= broken
                alive &= ~broken
                stepping = alive.copy()
                rewards[:] = 0.0
                list(pool.map(lambda indices: advance(indices, actions), chunks))
                returns += np.where(stepping & ~unstable, rewards, 0.0)
                if recording is not None and (stepping[0]):
                    recording["qpos"].append(datas[0].qpos.copy())
                    recording["xpos"].append(datas[0].xpos.copy())
                    recording["xquat"].append(datas[0].xquat.copy())
                    recording["action"].append(actions[0].copy())
                    recording["reward"].append(rewards[0])
        returns = np.where(unstable, WORST_FITNESS, returns)
        if recording is not None:
            recording = {k: np.asarray(v) for k, v in recording.items()}
            recording["dt"] = self.model.opt.timestep * FRAME_SKIP
        return Episodes(returns, lengths, unstable, sums, squares, seen_steps, recording)


NORMALIZE_FRACTION = 0.1  # of a generation's episodes (at least one) feed the observation statistics


def _episode_seeds(key, count: int) -> np.ndarray:
    """Reset seeds of one generation's episodes, from the evaluation key (the runner folds in
    the iteration), so a run is reproducible and every generation sees fresh reset noise."""
    import jax

    if key is None:
        return np.arange(count, dtype=np.int64)
    words = np.asarray(jax.random.key_data(key), dtype=np.uint64).ravel()
    base = int(words[-1] ^ (words[0] << np.uint64(32))) % 2**62
    return (base + np.arange(count, dtype=np.int64)) % 2**62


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

    def build(normalizer: ObservationNormalizer | None, learning: bool) -> Landscape:
        learns = learning and normalizer is not None

        # A generation in parts (Parts; the Ray backend's workers evaluate some each): the reset
        # seeds and the frozen statistics come from the whole batch, each part returns its
        # episodes' observation sums, and they are added in batch order.
        def begin(key, size):
            return {"base_seeds": _episode_seeds(key, size),
                    "normalization": normalizer.frozen() if normalizer is not None else None,
                    "keep": max(1, round(NORMALIZE_FRACTION * size)) if learns else 0}

        def evaluate(context, thetas, first):
            thetas = np.asarray(thetas, dtype=float).reshape(-1, policy.size)
            seeds = context["base_seeds"][first:first + len(thetas)]
            keep = max(0, min(len(thetas), context["keep"] - first))
            episodes = task.episodes(thetas, seeds, context["normalization"], keep=keep)
            extra = (episodes.observation_sums, episodes.observation_squares, episodes.observation_counts) if keep else None
            return episodes.returns, extra

        def finish(context, extras):
            extras = [extra for extra in extras if extra is not None]
            if learns and extras:
                normalizer.include_sums(np.concatenate([e[0] for e in extras]).sum(axis=0),
                                        np.concatenate([e[1] for e in extras]).sum(axis=0),
                                        float(np.concatenate([e[2] for e in extras]).sum()))

        def fitness(thetas, key=None):
            thetas = np.asarray(thetas, dtype=float)
            flat = thetas.reshape(-1, policy.size)
            context = begin(key, len(flat))
            returns, extra = evaluate(context, flat, 0)
            finish(context, [extra])
            return returns.reshape(thetas.shape[:-1])

        def replay(theta, seed=0):
            frozen = normalizer.frozen() if normalizer is not None else None
            recording = task.episodes(theta[None], np.array([seed], dtype=np.int64), frozen, record=True).recording
            return bodies.rollout(task.model, recording["dt"], recording["xpos"], recording["xquat"], recording["reward"])

        def frozen_at(state: dict) -> Landscape:
            restored = ObservationNormalizer.from_state(state["normalizer"])
            if restored.size != OBSERVATIONS:
                raise ValueError(f"observation statistics of size {restored.size}, the humanoid has {OBSERVATIONS}")
            return build(restored, learning=False)

        return Landscape(
            name=name,
            description=f"Humanoid-v5 (gymnasium's model, return for return), {episode_steps} steps, "
                        f"{'linear' if not hidden else 'MLP ' + '-'.join(map(str, hidden))} policy"
                        f"{', observation normalization' if normalize_observations else ''}",
            dimension=policy.size,
            start=tuple(np.zeros(policy.size)),
            fitness_fn=fitness,
            deterministic=False,
            pure_jax=False,
            constants={
                "policy_sizes": list(policy.sizes),
                "layers": policy.layers,
                "episode_steps": episode_steps,
                "frame_skip": FRAME_SKIP,
                "observation_normalization": normalize_observations,
                "normalize_fraction": NORMALIZE_FRACTION,
                "worst_fitness": WORST_FITNESS,
                "reward": "1.25 forward velocity + 5 healthy - 0.1 |action|^2 - min(5e-7 |cfrc_ext|^2, 10)",
            },
            state_fn=(lambda: {"normalizer": normalizer.state()}) if normalizer is not None else None,
            frozen_fn=frozen_at if normalizer is not None else None,
            rollout_fn=replay,
            parts_fn=lambda: Parts(begin, evaluate, finish),
            load_state_fn=(lambda state: normalizer.load(state["normalizer"])) if learns else None,
        )

    return build(ObservationNormalizer(OBSERVATIONS) if normalize_observations else None, learning=True)
