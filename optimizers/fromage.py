"""Fromage (Bernstein, Vahdat, Yue & Liu 2020), "On the distance between two neural networks and
the stability of learning", as an optax GradientTransformation; Kurenkov & Maksudov (2021) train
their pendulum policy with it.

Per layer (weights and bias together), for parameters p and gradient g of the loss:

    p <- (p - lr g |p| / |g|) / sqrt(1 + lr^2),

a step of relative size lr whatever the gradient's scale, with the division keeping the norm
from growing. Where |p| or |g| is 0 the layer takes a plain SGD step and is divided all the
same, p <- (p - lr g) / sqrt(1 + lr^2), as Bernstein et al.'s and Kurenkov & Maksudov's code do.

sigmascope's parameters are one flat vector; ``layers`` gives the parameters per layer in vector
order (a policy's ``layers``; a landscape names its own in ``constants["layers"]``, and the
runners pass them in). Without it the whole vector is one layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import optax


class FromageState(NamedTuple):
    pass


def fromage(learning_rate: float, layers: Sequence[int] | None = None) -> optax.GradientTransformation:
    """The transformation; ``updates`` in are loss gradients, out are parameter increments.
    ``layers``: parameters per layer, in vector order (None: one layer)."""

    def init(params):
        return FromageState()

    def update(gradients, state, params=None):
        if params is None:
            raise ValueError("fromage needs the parameters: update(gradients, state, params)")
        sizes = list(layers) if layers is not None else [params.shape[0]]
        if sum(sizes) != params.shape[0]:
            raise ValueError(f"fromage's layers hold {sum(sizes)} parameters, the vector {params.shape[0]}")
        pieces, start = [], 0
        for size in sizes:
            p, g = params[start:start + size], gradients[start:start + size]
            start += size
            p_norm, g_norm = jnp.linalg.norm(p), jnp.linalg.norm(g)
            # |p| / |g| scales the step to the layer's size; where either is 0, a plain step
            ratio = jnp.where((p_norm > 0) & (g_norm > 0), p_norm / jnp.where(g_norm > 0, g_norm, 1.0), 1.0)
            new = (p - learning_rate * ratio * g) / jnp.sqrt(1 + learning_rate**2)
            pieces.append(new - p)
        return jnp.concatenate(pieces), state

    return optax.GradientTransformation(init, update)
