"""``Episodic`` for the MuJoCo pendulum swing-up (``base.Episodic``), and what the policy sees of
the rig (``ObservedHistory``: the swing-up's own episodes read it too): the policy-gradient
baselines step the rig's batched physics (all slots in one MuJoCo ``rollout`` call per control
step), its observed history, sensor noise and actuation delay. A step's reward is its share of
the swing-up cost, -(E_t - E_target)^2 in J^2, so an episode's return is the landscape's
fitness. ``pendulum``'s landscape class mixes it in."""

from __future__ import annotations

import numpy as np

HISTORY = 4  # (q, q') pairs the policy sees
OBSERVED_OFFSET = 1.5 * np.pi  # q = phi + 3 pi / 2: the paper's frame, hanging at 1.5 pi
# The sensor noise's generators (one per episode) draw on their own stream of the episode's seed,
# apart from a world's noise and pushes (``dynamics.WORLD_STREAM``) drawn from the same seed.
SENSOR_STREAM = 2
NOISE_BLOCK = 50  # control steps of noise drawn at once per episode (numpy's calls cost more than its draws)


class ObservedHistory:
    """What the policies see: the last ``HISTORY`` (q, q') pairs of each episode, newest first,
    q = phi + 3 pi / 2 in rad and q' in rad/s, at first all the resting state; with sensor noise,
    each reading gets its own Gaussian draw (std ``sensor_noise``) from its episode's own
    generator, seeded by the episode's seed (``seeds``, one per episode) on ``SENSOR_STREAM``, so
    an episode reads the same noise whatever batch it runs in."""

    def __init__(self, count: int, sensor_noise: float, seeds=None):
        self.pairs = np.zeros((count, 2 * HISTORY))
        self.pairs[:, 0::2] = OBSERVED_OFFSET  # hanging at rest
        self.sensor_noise = sensor_noise
        if sensor_noise:
            seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
            if len(seeds) != count:
                raise ValueError(f"{count} episodes need {count} sensor-noise seeds, got {len(seeds)}")
            self.rngs = [np.random.default_rng((SENSOR_STREAM, int(seed))) for seed in seeds]
            self.noise, self.read = np.zeros((0, count, 2 * HISTORY)), 0

    def seen(self) -> np.ndarray:
        """The (P, 8) observations of this step, noisy if the rig's sensors are."""
        if not self.sensor_noise:
            return self.pairs
        if self.read == len(self.noise):  # each generator's next NOISE_BLOCK readings in one call
            self.noise = np.stack([rng.standard_normal((NOISE_BLOCK, 2 * HISTORY)) for rng in self.rngs], axis=1)
            self.read = 0
        self.read += 1
        return self.pairs + self.sensor_noise * self.noise[self.read - 1]

    def push(self, angle: np.ndarray, velocity: np.ndarray) -> None:
        """Shift in the state after a step: hinge angles phi (P,), rad, and velocities (P,), rad/s."""
        history = self.pairs
        history[:, 2:] = history[:, :-2]
        history[:, 0], history[:, 1] = angle + OBSERVED_OFFSET, velocity


class PendulumSlots:
    """``count`` slots of the MuJoCo pendulum rig (``PendulumRig``, ``EpisodeSlots``), each
    episode from hanging at rest; ``seed`` draws the sensor noise, if the rig has any."""

    def __init__(self, task, count: int, seed: int, worst_fitness: float):
        from sigmascope.landscapes.mujoco.batch import ActuationDelay, BatchedPhysics

        self.rig = task.rig
        self.physics = BatchedPhysics(task.model, count)
        self.resting_state = self.physics.state[0].copy()
        self.history = ObservedHistory(count, 0.0)  # noise-free history; the noise is drawn per reading here
        self.resting_pairs = self.history.pairs[0].copy()
        self.delay = ActuationDelay(self.rig.delay, count)
        self.rng, self.worst = np.random.default_rng(seed), worst_fitness

    def _read(self, pairs: np.ndarray) -> np.ndarray:
        noise = self.rig.sensor_noise
        return pairs + noise * self.rng.standard_normal(pairs.shape) if noise else pairs.copy()

    def observations(self) -> np.ndarray:
        return self._read(self.history.pairs)

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.physics.state[i], self.history.pairs[i] = self.resting_state, self.resting_pairs
        self.delay.pending[:, i] = 0.0
        return self._read(self.history.pairs[i])

    def snapshot(self) -> dict[str, np.ndarray]:
        """Every slot mid-episode as arrays (``EpisodeSlots.snapshot``): its physics state,
        observed history and pending commands, and the sensor noise's generator state."""
        return {"physics": self.physics.state.copy(), "history": self.history.pairs.copy(),
                "delay": self.delay.pending.copy(), "noise": generator_words(self.rng)}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        self.physics.state[...], self.history.pairs[...] = arrays["physics"], arrays["history"]
        self.delay.pending[...] = arrays["delay"]
        load_generator_words(self.rng, arrays["noise"])

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rig, physics = self.rig, self.physics
        command = self.delay.apply(np.asarray(actions, float)[:, 0])
        state = physics.step(command[:, None])
        angle, velocity = state[:, physics.qpos_column].copy(), state[:, physics.qvel_column].copy()
        self.history.push(angle, velocity)
        with np.errstate(invalid="ignore", over="ignore"):
            rewards = -(0.5 * rig.inertia * velocity ** 2 - rig.mgl * np.cos(angle)) ** 2  # J^2: the cost's step
        unstable = ~np.isfinite(rewards)
        return np.where(unstable, self.worst, rewards), unstable, np.zeros(len(unstable), bool)


def generator_words(rng: np.random.Generator) -> np.ndarray:
    """A PCG64 generator's state as six unsigned 64-bit words (its 128-bit state and increment,
    and the buffered 32 bits), so that a checkpoint holds it as an array."""
    state = rng.bit_generator.state
    words = [state["state"]["state"], state["state"]["inc"]]
    return np.array([w >> 64 for w in words] + [w & (2**64 - 1) for w in words]
                    + [state["has_uint32"], state["uinteger"]], dtype=np.uint64)


def load_generator_words(rng: np.random.Generator, words) -> None:
    """Put ``generator_words``' state back into ``rng``."""
    high, low = [int(w) for w in words[:2]], [int(w) for w in words[2:4]]
    rng.bit_generator.state = {"bit_generator": "PCG64",
                               "state": {"state": high[0] << 64 | low[0], "inc": high[1] << 64 | low[1]},
                               "has_uint32": int(words[4]), "uinteger": int(words[5])}


class EpisodicSwingUp:
    """``Episodic`` of the swing-up landscape's functions (``pendulum``), whose ``task`` is the
    ``PendulumRig`` and ``worst_fitness`` an unstable step's reward: the policy outputs a current
    (A), clipped to the limit, for ``rig.steps`` steps; no observation normalization. The slots
    see what the rig's episodes see (``ObservedHistory``); their sensor noise is one generator
    of the slots' ``seed``, which the learner that owns the batch gives (as a generation's
    positional seeds are the optimizer's)."""

    discrete, normalizer = False, None

    @property
    def policy(self):
        return self.task.policy

    @property
    def episode_steps(self) -> int:
        return self.task.rig.steps

    def env_actions(self, actions) -> np.ndarray:
        limit = self.task.rig.current_limit
        return np.clip(actions, -limit, limit)

    def episode_slots(self, count: int, seed: int) -> PendulumSlots:
        return PendulumSlots(self.task, count, seed, self.worst_fitness)
