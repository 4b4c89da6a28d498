"""Rollouts of a stochastic policy for the policy-gradient baselines, on the same episodes the
evolution strategies score: a ``jax:`` landscape's environment, policy network, action map and
step limit (its task, a ``landscapes.base.SteppedInJax``), N environments stepped together in one
compiled ``lax.scan``.

The stochastic policy is the landscape's deterministic one with noise on its outputs y (the
network's last layer, after the landscape's squash if it has one): for a Box action, u ~ N(y,
diag(exp(log_std))^2) is what the policy-gradient treats as the action, and the environment gets
the landscape's action map of u, clipped to the action bounds (gym's ClipAction); for a
Discrete action, a ~ softmax(y) is the action, where the landscape takes argmax(y). The mean
network's parameters theta are therefore a point of the ES landscape: the deterministic policy a
run record keeps is the one the landscape's fitness scores.

Episodes end at termination or at the landscape's ``episode_steps`` (truncation); an ended
environment is reset at once from its next key, as gymnasium's vector environments do, and
the trajectory keeps the observation after the last step (``next_observations``) so that a
truncated step can bootstrap from its value. Environment steps are counted as the ES tasks
count them: one per ``env.step``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers.policy_gradient.distributions import policy_distribution


@functools.lru_cache(maxsize=64)
def network_outputs(policy):
    """``outputs_fn(theta, observations (B, d)) -> (B, a)`` of a landscape policy (a frozen,
    hashable ``Policy``), one function object per policy shape: the updates take it as a static
    argument, so every run of the same policy shape reuses their compiled programs."""
    def outputs(theta, observations):
        return jax.vmap(policy.act_jax, in_axes=(None, 0))(theta, observations)

    return outputs


class Environments(NamedTuple):
    """N environments between two collections: the state, steps into the episode and return so far."""

    states: jnp.ndarray  # (N, s)
    elapsed: jnp.ndarray  # (N,) steps taken in the current episode
    returns: jnp.ndarray  # (N,) undiscounted return of the current episode so far


class Trajectory(NamedTuple):
    """T steps of N environments, each field (T, N, ...)."""

    observations: jnp.ndarray  # what the policy saw (after the landscape's observation scaling)
    actions: jnp.ndarray  # u (Gaussian, (T, N, a)) or the category (T, N) ints
    log_probs: jnp.ndarray  # of the actions under the policy that took them
    rewards: jnp.ndarray
    terminated: jnp.ndarray  # the episode ended in a terminal state: no value after it
    ended: jnp.ndarray  # terminated, or truncated at the step limit
    next_observations: jnp.ndarray  # the observation after the step, before any reset
    episode_returns: jnp.ndarray  # the whole episode's return where ``ended``, else NaN


class JaxRollouts:
    """Collects ``Trajectory`` batches of a ``jax:`` landscape's task (``landscape.task``, a
    ``SteppedInJax``: its ``reset``, ``observe``, ``step`` and ``env_actions`` are traced)."""

    def __init__(self, task, environments: int):
        self.task, self.count = task, int(environments)
        self.policy, self.action_size, self.normalizer = task.policy, task.policy.sizes[-1], task.normalizer
        self.discrete = task.discrete

    @property
    def outputs(self):
        """The network's outputs y (B, a) for observations (B, d): the Gaussian's mean or the logits."""
        return network_outputs(self.policy)

    def collector(self):
        """``collect``, compiled (``steps`` static)."""
        return jax.jit(self.collect, static_argnums=3)

    def start(self, key) -> Environments:
        keys = jax.random.split(key, self.count)
        states = jax.vmap(self.task.reset)(keys)
        zeros = jnp.zeros(self.count, jnp.result_type(float))
        return Environments(states, jnp.zeros(self.count, jnp.int32), zeros)

    def snapshot(self) -> dict:
        """Nothing beyond the ``Environments``: a compiled collector keeps no state of its own."""
        return {}

    def restore(self, snapshot: dict) -> None:
        pass

    def collect(self, params, environments: Environments, key, steps: int) -> tuple[Environments, Trajectory]:
        """``steps`` steps of every environment under the stochastic policy of ``params``
        ({"theta", "log_std"}); traceable (the trainer compiles it)."""
        task, dtype = self.task, jnp.result_type(float)

        def step(carry, key):
            states, elapsed, returns = carry
            action_key, reset_key = jax.random.split(key)
            observations = jax.vmap(task.observe)(states)
            distribution = policy_distribution(params, self.outputs, observations, self.discrete)
            if self.discrete:
                actions = jax.random.categorical(action_key, distribution.logits)
            else:
                noise = jax.random.normal(action_key, distribution.mean.shape, dtype)
                actions = distribution.mean + jnp.exp(params["log_std"]) * noise
            first = elapsed == 0
            moved, rewards, terminated = jax.vmap(lambda s, a, f: task.step(s, task.env_actions(a), f))(
                states, actions, first)
            elapsed, returns = elapsed + 1, returns + rewards
            ended = terminated | (elapsed >= task.episode_steps)
            fresh = jax.vmap(task.reset)(jax.random.split(reset_key, self.count))
            out = Trajectory(observations, actions, distribution.log_prob(actions), rewards, terminated, ended,
                             jax.vmap(task.observe)(moved), jnp.where(ended, returns, jnp.nan))
            carry = (jnp.where(ended[:, None], fresh, moved), jnp.where(ended, 0, elapsed),
                     jnp.where(ended, 0.0, returns))
            return carry, out

        carry, trajectory = jax.lax.scan(step, tuple(environments), jax.random.split(key, steps))
        return Environments(*carry), trajectory
