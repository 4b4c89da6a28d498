"""Fitness shaping: turn a population's raw fitness into the weights of the gradient estimate.

Salimans et al. (2017) rank-transform returns so that the update is invariant to the scale of
the fitness and robust to outliers; Lehman et al. (2018) reason about the raw (unshaped)
Gaussian-smoothed fitness, which ``"none"`` keeps. All functions map fitness[P] -> weights[P]
and expect finite input (the optimizer base replaces non-finite values first).
"""

from __future__ import annotations

import jax.numpy as jnp


def none(fitness):
    """Raw fitness: the ES estimate is then unbiased for the smoothed fitness gradient."""
    return fitness


def centered_ranks(fitness):
    """Salimans 2017: rank / (P - 1) - 0.5, so weights lie in [-0.5, 0.5] and sum to 0.

    Ties are broken by position (as argsort does), which keeps the transform deterministic.
    """
    size = fitness.shape[-1]
    ranks = jnp.argsort(jnp.argsort(fitness, axis=-1), axis=-1)
    return ranks / (size - 1) - 0.5


def z_score(fitness):
    """(f - mean) / std, with std floored at 1e-8 so a flat population gives zero weights."""
    centred = fitness - jnp.mean(fitness, axis=-1, keepdims=True)
    return centred / jnp.maximum(jnp.std(fitness, axis=-1, keepdims=True), 1e-8)


SHAPINGS = {"none": none, "centered_ranks": centered_ranks, "z_score": z_score}
