"""The two action distributions of the policy-gradient baselines, as OpenAI baselines' MuJoCo and
Atari policies use them (``baselines/common/distributions.py``):

- ``DiagonalGaussian``: continuous actions, N(mean(s), diag(exp(log_std))^2), the mean the
  network's output and log_std a free parameter vector that does not depend on the state
  (``DiagGaussianPd`` with its ``pi/logstd`` variable).
- ``Categorical``: discrete actions, softmax(logits(s)) (``CategoricalPd``).

Both are small NamedTuples (so pytrees: ``jax.lax.stop_gradient`` freezes an old policy) with
the same three per-sample methods over a batch of B states: ``log_prob(actions) -> (B,)``,
``kl(other) -> (B,)`` = KL(self || other), and ``entropy() -> (B,)``; all in nats. Which one a
batch needs follows from its actions: integer actions are discrete (``is_discrete``).

Float64-safe: nothing here fixes a dtype, and the categorical works from ``log_softmax``
(logits shifted by their maximum), never from probabilities that underflow to 0 and then meet a
log.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

HALF_LOG_TWO_PI = 0.5 * math.log(2.0 * math.pi)


class DiagonalGaussian(NamedTuple):
    """N(mean, diag(exp(log_std))^2) per state: mean (B, a), log_std (a,) shared by all states."""

    mean: jnp.ndarray
    log_std: jnp.ndarray

    def log_prob(self, actions):
        """log density of actions (B, a): -1/2 |(x - mean) / std|^2 - sum(log_std) - a/2 log(2 pi)."""
        z = (actions - self.mean) * jnp.exp(-self.log_std)
        return -0.5 * jnp.sum(z * z, axis=-1) - jnp.sum(self.log_std) - self.mean.shape[-1] * HALF_LOG_TWO_PI

    def kl(self, other: DiagonalGaussian):
        """KL(self || other) per state, the closed form summed over the a independent dimensions:
        log(s1 / s0) + (s0^2 + (m0 - m1)^2) / (2 s1^2) - 1/2."""
        variance_ratio = jnp.exp(2.0 * (self.log_std - other.log_std))
        squared_gap = (self.mean - other.mean) ** 2 * jnp.exp(-2.0 * other.log_std)
        terms = other.log_std - self.log_std + 0.5 * (variance_ratio + squared_gap) - 0.5
        return jnp.sum(terms, axis=-1)

    def entropy(self):
        """sum(log_std) + a/2 log(2 pi e), the same for every state, repeated per state (B,)."""
        per_state = jnp.sum(self.log_std) + self.mean.shape[-1] * (HALF_LOG_TWO_PI + 0.5)
        return jnp.broadcast_to(per_state, self.mean.shape[:-1])


class Categorical(NamedTuple):
    """softmax(logits) per state: logits (B, k), actions integers in [0, k)."""

    logits: jnp.ndarray

    def log_probs(self):
        """log p over the k categories (B, k), normalized stably (logits minus their maximum)."""
        return jax.nn.log_softmax(self.logits, axis=-1)

    def log_prob(self, actions):
        """log p(action) for integer actions (B,)."""
        picked = jnp.take_along_axis(self.log_probs(), actions[..., None].astype(jnp.int32), axis=-1)
        return picked[..., 0]

    def kl(self, other: Categorical):
        """KL(self || other) = sum_k p_k (log p_k - log q_k) per state."""
        log_p = self.log_probs()
        return jnp.sum(jnp.exp(log_p) * (log_p - other.log_probs()), axis=-1)

    def entropy(self):
        """-sum_k p_k log p_k per state."""
        log_p = self.log_probs()
        return -jnp.sum(jnp.exp(log_p) * log_p, axis=-1)


def is_discrete(actions) -> bool:
    """Integer actions (B,) are a categorical policy's; float actions (B, a) a Gaussian's."""
    return bool(jnp.issubdtype(actions.dtype, jnp.integer))


def policy_distribution(params, outputs_fn, observations, discrete: bool):
    """The policy's distribution at ``observations`` (B, d): ``outputs_fn(params["theta"],
    observations)`` (B, a) is the Gaussian's mean with ``params["log_std"]``, or the logits
    (``log_std`` then absent or ignored)."""
    outputs = outputs_fn(params["theta"], observations)
    if discrete:
        return Categorical(outputs)
    return DiagonalGaussian(outputs, params["log_std"])
