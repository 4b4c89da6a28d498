"""Fromage (Bernstein, Vahdat, Yue & Liu 2020), "On the distance between two neural networks and
the stability of learning", as an optax GradientTransformation; Kurenkov & Maksudov (2021) train
their pendulum policy with it.

Per layer (weights and bias together), for parameters p and gradient g of the loss:

    p <- (p - lr g |p| / |g|) / sqrt(1 + lr^2),

a step of relative size lr whatever the gradient's scale, with the division keeping the norm
from growing. Where |p| or |g| is 0 the layer takes a plain SGD step, p <- p - lr g.

sigmascope's parameters are one flat vector; ``segments`` gives the layers as (start, stop)
slices of it (a policy's layout says where they are). Without it the whole vector is one layer.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax.numpy as jnp
import optax


class FromageState(NamedTuple):
    pass


def fromage(learning_rate: float, segments: Sequence[tuple[int, int]] | None = None) -> optax.GradientTransformation:
    """The transformation; ``updates`` in are loss gradients, out are parameter increments."""

    def init(params):
        return FromageState()

    def update(gradients, state, params=None):
        if params is None:
            raise ValueError("fromage needs the parameters: update(gradients, state, params)")
        bounds = segments if segments is not None else ((0, params.shape[0]),)
        pieces = []
        for start, stop in bounds:
            p, g = params[start:stop], gradients[start:stop]
            p_norm, g_norm = jnp.linalg.norm(p), jnp.linalg.norm(g)
            scaled = (p - learning_rate * g * p_norm / jnp.where(g_norm > 0, g_norm, 1.0)) / jnp.sqrt(
                1 + learning_rate**2
            )
            plain = p - learning_rate * g
            new = jnp.where((p_norm > 0) & (g_norm > 0), scaled, plain)
            pieces.append(new - p)
        covered = sum(stop - start for start, stop in bounds)
        if covered != params.shape[0]:
            raise ValueError(f"fromage segments cover {covered} of {params.shape[0]} parameters")
        return jnp.concatenate(pieces), state

    return optax.GradientTransformation(init, update)
