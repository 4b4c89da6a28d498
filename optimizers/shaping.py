"""Fitness shaping: turn a population's raw fitness into the weights of the gradient estimate.

Salimans et al. (2017) rank-transform returns so that the update is invariant to the scale of
the fitness and robust to outliers; Lehman et al. (2018) reason about the raw (unshaped)
Gaussian-smoothed fitness, which ``"none"`` keeps. All functions map one population's fitness[P] -> weights[P]
and expect finite input (the optimizer base replaces non-finite values first).
"""

from __future__ import annotations

import jax.numpy as jnp


def none(fitness):
    """Raw fitness: the ES estimate is then unbiased for the smoothed fitness gradient."""
    return fitness


def centered_ranks(fitness):
    """Salimans 2017: rank / (P - 1) - 0.5, so weights lie in [-0.5, 0.5] and sum to 0.

    Tied values share their average rank (scipy's ``rankdata(method="average")``). Breaking
    ties by position instead would bias the estimate on a plateau: with antithetic pairs laid
    out as (+eps..., -eps...), every +eps would outrank its -eps twin and a flat population
    would still push the mean along -sum(eps).
    """
    size = fitness.shape[0]
    ordered = jnp.sort(fitness)
    below = jnp.searchsorted(ordered, fitness, side="left")
    not_above = jnp.searchsorted(ordered, fitness, side="right")
    ranks = (below + not_above - 1).astype(fitness.dtype) / 2
    return ranks / (size - 1) - 0.5


def z_score(fitness):
    """(f - mean) / std, with std floored at 1e-8 so a flat population gives zero weights."""
    size = fitness.shape[0]
    centred = fitness - tree_sum(fitness) / size
    return centred / jnp.maximum(jnp.sqrt(tree_sum(centred**2) / size), 1e-8)


def tree_sum(values):
    """Sum of a 1-D array by pairwise halving: elementwise adds in a fixed order.

    ``jnp.sum`` leaves the order to XLA, which picks it by how the reduction is fused and
    vectorized, so a run's sums could change in the last bit with the other runs that share
    its compiled call. Determinism (docs/design.md) asks for bit-identical records.
    """
    size = values.shape[0]
    width = 1 << max(size - 1, 0).bit_length()
    values = jnp.pad(values, (0, width - size))
    while values.shape[0] > 1:
        values = values[0::2] + values[1::2]
    return values[0]


SHAPINGS = {"none": none, "centered_ranks": centered_ranks, "z_score": z_score}
