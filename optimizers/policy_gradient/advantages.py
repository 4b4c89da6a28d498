"""What TRPO and PPO share besides the distributions: the batch of transitions, generalized
advantage estimation, and the small tanh MLP that serves as value network (and, if wanted, as
the policy's network).

GAE (Schulman, Moritz, Levine, Jordan & Abbeel 2016, "High-Dimensional Continuous Control Using
Generalized Advantage Estimation", eq. 16), over T steps of N parallel environments:

    delta_t = r_t + gamma V(s_{t+1}) (1 - terminated_t) - V(s_t)
    A_t     = delta_t + gamma lam (1 - ended_t) A_{t+1},        A_T = 0,

``ended`` = terminated or truncated. Baselines (``trpo_mpi.add_vtarg_and_adv``,
``ppo2/runner.py``) has one ``done`` flag for both: a time-limit truncation stops the credit
*and* the bootstrap there, as if the state were terminal. Here a truncated step still
bootstraps from V of its true next observation (``next_values``, which the rollout must compute
before it resets the environment), and only a true termination drops it (Pardo, Tavakoli,
Levdik & Kormushev 2018, "Time Limits in Reinforcement Learning"). The last step of the batch,
if not ended, bootstraps from ``next_values`` too, as baselines' ``nextvpred``/``last_values``
do. The value targets are the lambda-returns A_t + V(s_t) (baselines' ``tdlamret``).

The MLP uses the layout of ``sigmascope.landscapes.mujoco.policy``: for layer sizes (d_0, ...,
d_L) a flat vector of, layer after layer, W_l as d_l rows of d_{l-1} (row-major) and b_l; tanh
on hidden layers, linear output. Its initialization is baselines' (``a2c/utils.fc``): orthogonal
weights of gain sqrt(2) for hidden layers, ``output_scale`` for the last (1 for the value head,
0.01 for a policy's mean or logits, ``common/policies.py``), zero biases.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp


class Batch(NamedTuple):
    """B transitions, the (T, N) arrays of a rollout flattened to T N rows."""

    observations: jnp.ndarray  # (B, d)
    actions: jnp.ndarray  # (B, a) float for a Gaussian policy, (B,) int for a categorical one
    log_probs: jnp.ndarray  # (B,) log pi_behaviour(action | observation), nats
    advantages: jnp.ndarray  # (B,) GAE estimates, unstandardized (the algorithms standardize)
    returns: jnp.ndarray  # (B,) value targets: advantages + the behaviour's value estimates


def gae(rewards, values, next_values, terminated, ended, gamma, lam):
    """GAE(gamma, lam) over (T, N) arrays: ``rewards`` r_t, ``values`` V(s_t), ``next_values``
    V(s_{t+1}) of the observation that step t really produced (also for the last step and for a
    truncated one), ``terminated`` (a terminal state: no bootstrap) and ``ended`` (terminated or
    truncated: no credit flows back across it), booleans or 0/1. Returns (advantages, returns),
    both (T, N), returns = advantages + values (the lambda-return value targets)."""
    dtype = jnp.result_type(rewards, values, next_values)
    not_terminal = 1.0 - jnp.asarray(terminated, dtype)
    continues = 1.0 - jnp.asarray(ended, dtype)
    deltas = rewards + gamma * next_values * not_terminal - values

    def backward(next_advantage, step):
        delta, carries_on = step
        advantage = delta + gamma * lam * carries_on * next_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(deltas[0]), (deltas, continues), reverse=True)
    return advantages, advantages + values


def standardized(advantages, epsilon=0.0):
    """(A - mean A) / (std A + epsilon), the population std (numpy's ddof 0) as baselines takes
    it: TRPO with no epsilon (``trpo_mpi.py``), PPO with 1e-8 per minibatch (``ppo2/model.py``)."""
    return (advantages - jnp.mean(advantages)) / (jnp.std(advantages) + epsilon)


class MLP(NamedTuple):
    """A tanh MLP on a flat parameter vector, batched over inputs (B, d_0) -> (B, d_L).

    Baselines' MuJoCo networks: two hidden layers of 32 for TRPO (``trpo_mpi/defaults.py``),
    of 64 for PPO (``common/models.mlp``'s default), the value network a copy of the policy's
    body (``value_network='copy'``) with a single output."""

    sizes: tuple[int, ...]  # (inputs, hidden widths..., outputs)
    output_scale: float = 1.0  # gain of the last layer's orthogonal initialization

    @property
    def size(self) -> int:
        """Number of parameters: sum over layers of d_l d_{l-1} + d_l."""
        return sum(d_out * d_in + d_out for d_in, d_out in zip(self.sizes[:-1], self.sizes[1:]))

    def init(self, key, dtype=None):
        """A flat parameter vector, initialized as baselines does (see the module)."""
        dtype = dtype or jax.dtypes.canonicalize_dtype(jnp.float64)
        pieces = []
        layers = list(zip(self.sizes[:-1], self.sizes[1:]))
        for index, (d_in, d_out) in enumerate(layers):
            gain = self.output_scale if index == len(layers) - 1 else math.sqrt(2.0)
            key, layer_key = jax.random.split(key)
            weights = jax.nn.initializers.orthogonal(gain)(layer_key, (d_out, d_in), dtype)
            pieces += [weights.ravel(), jnp.zeros(d_out, dtype)]
        return jnp.concatenate(pieces)

    def outputs(self, theta, inputs):
        """The network's outputs (B, d_L) for inputs (B, d_0)."""
        x, offset = inputs, 0
        layers = list(zip(self.sizes[:-1], self.sizes[1:]))
        for index, (d_in, d_out) in enumerate(layers):
            weights = theta[offset:offset + d_out * d_in].reshape(d_out, d_in)
            bias = theta[offset + d_out * d_in:offset + d_out * d_in + d_out]
            offset += d_out * d_in + d_out
            x = x @ weights.T + bias
            if index < len(layers) - 1:
                x = jnp.tanh(x)
        return x

    def values(self, theta, inputs):
        """A single-output network's values (B,): the value function's ``value_fn``."""
        return self.outputs(theta, inputs)[..., 0]
