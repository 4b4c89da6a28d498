"""Rollouts of a stochastic policy on a landscape whose episodes step in Python and C (``gym:``
tasks, the humanoid, the MuJoCo pendulum), for the policy-gradient baselines:
``rollouts.JaxRollouts``' contract in numpy.

N episode slots of the landscape's task (an ``Episodic``, ``landscapes.base``: its
``episode_slots``, implemented beside the task, with the same physics, observations, rewards
and batching as its ES episodes) step in lockstep; the episodes count their own steps up to the
task's ``episode_steps``, and end sooner where the slots say terminated or truncated. The policy
is the landscape's network in numpy, its noise as ``rollouts``' module docstring says (Gaussian
on the outputs, the landscape's action map, clipped to the bounds; or a category drawn from
softmax(outputs)). Resets take the seeds ``gym_env.episode_seeds`` draws from the collection's
key, one per episode in the order the episodes begin, so a run is reproducible. With observation
normalization (a ``gym:`` landscape's ``normalize_observations``, the humanoid's), the
landscape's running statistics normalize what the policy sees, frozen for a collection and then
updated from all of its raw observations, as baselines' TRPO updates its running mean and
variance from each batch.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from sigmascope.optimizers.policy_gradient.rollouts import Environments, Trajectory, network_outputs


class SteppedRollouts:
    """Collects ``Trajectory`` batches of an ``Episodic`` task's episodes (``landscape.task``)
    under its policy: ``task.episode_slots(count, seed)`` makes the episode slots, and
    ``task.env_actions`` maps the policy's actions (N, a) to the env's (the landscape's action
    map, clipped). ``task.normalizer`` (the landscape's running observation statistics, Salimans
    et al. 2017, or None): the policy sees observations normalized with its statistics frozen for
    a collection, and ``sums`` holds the collection's raw observation sums for the trainer to add
    afterwards."""

    def __init__(self, task, environments: int):
        self.task, self.policy, self.episode_steps = task, task.policy, task.episode_steps
        self.env_actions, self.discrete, self.normalizer = task.env_actions, task.discrete, task.normalizer
        self.count = int(environments)
        self.action_size = self.policy.sizes[-1]
        self.steps, self.seeds, self.used, self.sums = None, np.zeros(0, np.int64), 0, None

    @property
    def outputs(self):
        """The network's outputs (B, a), in JAX (the policy-gradient updates differentiate them)."""
        return network_outputs(self.policy)

    def collector(self):
        return self.collect  # numpy: nothing to compile

    def start(self, key) -> Environments:
        from sigmascope.landscapes.gym_env import episode_seeds

        seeds = episode_seeds(key, 2**20)  # episodes begin in order; plenty of seeds
        self.steps = self.task.episode_slots(self.count, int(seeds[-1]))  # the last seed draws the slots' own noise
        self.seeds, self.used = seeds[:-1], 0
        observations = np.stack([self.steps.restart(i, self._next_seed()) for i in range(self.count)])
        return Environments(observations, np.zeros(self.count, np.int64), np.zeros(self.count))

    def _next_seed(self) -> int:
        if self.used >= len(self.seeds):
            raise RuntimeError(f"{len(self.seeds)} episodes begun: the collector has no reset seed left")
        self.used += 1
        return int(self.seeds[self.used - 1])

    def snapshot(self) -> dict | None:
        """What a checkpoint needs beyond the ``Environments``: the reset seeds used so far and
        the slots' own state (their physics, ``EpisodeSlots.snapshot``); None when the slots
        cannot say theirs, and the run cannot be checkpointed."""
        take = getattr(self.steps, "snapshot", None)
        slots = take() if take is not None else None
        return None if slots is None else {"seeds_used": np.asarray(self.used, np.int64), "slots": slots}

    def restore(self, snapshot: dict) -> None:
        """Continue from ``snapshot()``'s values (a checkpoint's, checked against a fresh one's shapes)."""
        used = int(np.asarray(snapshot["seeds_used"]))
        if not 0 <= used <= len(self.seeds):
            raise ValueError(f"a checkpoint's collector used {used} reset seeds, of {len(self.seeds)}")
        self.used = used
        self.steps.restore({name: np.asarray(value) for name, value in snapshot["slots"].items()})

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
            rewards, terminated, truncated = slots.step(self.env_actions(actions))
            moved = slots.observations()
            elapsed, returns = elapsed + 1, returns + rewards
            ended = terminated | truncated | (elapsed >= self.episode_steps)
            for name, value in (("observations", seen(observations)), ("actions", actions), ("log_probs", log_probs),
                                ("rewards", rewards), ("terminated", terminated), ("ended", ended),
                                ("next_observations", seen(moved)),
                                ("episode_returns", np.where(ended, returns, np.nan))):
                fields[name].append(value)
            observations = moved.copy()  # the trajectory keeps ``moved``; restarts write over this one
            for i in np.flatnonzero(ended):
                observations[i] = slots.restart(int(i), self._next_seed())
            elapsed, returns = np.where(ended, 0, elapsed), np.where(ended, 0.0, returns)
        trajectory = Trajectory(**{name: np.stack(values) for name, values in fields.items()})
        return Environments(observations, elapsed, returns), trajectory
