"""The demo problem of Guided-ES (Maheswaranathan, Metz, Tucker, Choi & Sohl-Dickstein 2019),
from its reference notebooks: least squares with a biased, noisy surrogate gradient.

    loss(x) = |A x - b|^2 / (2 m),  A (m x n) and b (m) ~ N(0, 1),  m = 2000, n = 1000,
    fitness(x) = -loss(x)   (maximized, as everywhere in sigmascope)

The surrogate is a gradient *oracle*, not a function: with e = grad loss(x) = A^T (A x - b) / m,

    surrogate loss gradient = e + (bias + 1.5 noise) |e|,

``bias`` a fixed random unit vector (drawn once with the problem), ``noise`` a fresh random
unit vector on every call (the TF1 notebook; its JAX port drops the noise: ``noise_scale=0``).
Its direction is off by a wide angle and does not vanish at the optimum, so following it
plateaus; Guided-ES uses only its span. The landscape exposes the fitness gradient, i.e. the
negative of the above.

The optimum is found by least squares (``numpy.linalg.lstsq``); ``optimum_fitness`` in the
constants is f*, so reports can plot loss - loss* = f* - fitness.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape

ROWS, COLUMNS = 2000, 1000  # m, n
PROBLEM_SEED = 0
NOISE_SCALE = 1.5


@functools.lru_cache(maxsize=4)
def problem(rows: int = ROWS, columns: int = COLUMNS, seed: int = PROBLEM_SEED):
    """(A, b, bias, x*, loss*) drawn from numpy's PCG64 with ``seed``, float64."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((rows, columns))
    b = rng.standard_normal(rows)
    bias = rng.standard_normal(columns)
    bias /= np.linalg.norm(bias)
    solution = np.linalg.lstsq(a, b, rcond=None)[0]
    best_loss = float(np.sum((a @ solution - b) ** 2) / (2 * rows))
    return a, b, bias, solution, best_loss


def make(rows: int = ROWS, columns: int = COLUMNS, seed: int = PROBLEM_SEED,
         noise_scale: float = NOISE_SCALE) -> Landscape:
    a, b, bias, _, best_loss = problem(rows, columns, seed)
    # A x is computed as x times A^T, kept as its own (n, m) array: each run's x then meets
    # A^T's rows one after another, which XLA's CPU backend did 2.1x as fast for ten x at once
    # (1.4x for thirty) as the product with A's rows (A^T r is r times A, already that way round).
    transposed = np.ascontiguousarray(a.T)

    def product(thetas, dtype):
        """A x for each x of ``thetas`` (..., n)."""
        return jnp.einsum("nm,...n->...m", jnp.asarray(transposed, dtype), thetas)

    def loss(thetas, dtype):
        residual = product(thetas, dtype) - jnp.asarray(b, dtype)
        return jnp.sum(residual**2, axis=-1) / (2 * rows)

    def fitness(thetas, key=None):
        thetas = jnp.asarray(thetas)
        return -loss(thetas, thetas.dtype)

    def surrogate_gradient(theta, key):
        dtype = theta.dtype
        matrix = jnp.asarray(a, dtype)
        exact = (product(theta, dtype) - jnp.asarray(b, dtype)) @ matrix / rows
        noise = jax.random.normal(key, theta.shape, dtype)
        noise = noise / jnp.linalg.norm(noise)
        direction = jnp.asarray(bias, dtype) + noise_scale * noise
        return -(exact + direction * jnp.linalg.norm(exact))

    return Landscape(
        name="least-squares",
        description="Guided-ES demo: least squares, n = 1000, with a biased, noisy surrogate gradient",
        dimension=columns,
        start=(0.0,) * columns,
        fitness_fn=fitness,
        deterministic=True,
        pure_jax=True,
        surrogate_gradient_fn=surrogate_gradient,
        constants={
            "rows": rows,
            "columns": columns,
            "problem_seed": seed,
            "noise_scale": noise_scale,
            "optimum_fitness": -best_loss,
        },
    )
