"""Expected fitness against fitness at the mean, along a run (Lehman et al. 2018, Figure 3).

ES maximizes the expected fitness of its search distribution, E_z f(theta_t + sigma z), not
the fitness at its mean f(theta_t); on a donut the two part company (the mean sits in the hole
while the distribution's expected fitness keeps rising). A run record holds f(theta_t) and the
mean fitness of the optimizer's own samples; this module estimates the expected fitness afresh,
with new samples independent of the ones the optimizer used, as Lehman's figure does.

The distribution sampled at iteration t is the isotropic Gaussian N(theta_t, s_t^2 I), with s_t
the record's sigma at t turned into a per-coordinate spread by the optimizer
(``Optimizer.coordinate_sigma``): exactly OpenAI-ES's distribution, an isotropic stand-in for
Guided-ES, CMA-ES and the GA. Finite differences have no distribution (sigma 0): their
expected fitness is None.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope import optimizers
from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.records import RunRecord
from sigmascope.util.arrays import evenly_spaced

SAMPLES = 100
POINTS = 200  # iterations at which to estimate, at most (a screen shows no more)


def checkpoints(record: RunRecord, points: int = POINTS) -> np.ndarray:
    """Up to ``points`` iterations, evenly spread, among those whose mean the record kept, plus
    T (the final mean)."""
    kept = record.arrays.get("mean_iterations")
    kept = np.arange(record.iterations) if kept is None else np.asarray(kept)
    return np.append(kept[evenly_spaced(kept.size, points)], record.iterations)


def expected_fitness_along(record: RunRecord, landscape: Landscape, samples: int = SAMPLES, seed: int = 0,
                           points: int = POINTS) -> dict:
    """``{"iterations", "fitness_at_mean", "expected_fitness" (None without a distribution),
    "sigma", "samples"}`` at ``checkpoints(record, points)``."""
    iterations = checkpoints(record, points)
    trajectory = record.mean_trajectory  # the kept means, then the final one
    kept = record.arrays.get("mean_iterations")
    rows = iterations if kept is None else np.append(np.searchsorted(kept, iterations[:-1]), len(trajectory) - 1)
    means = trajectory[rows].astype(float)  # one compiled program for float32 and float64 runs
    sigmas = np.append(record.sigma, record.sigma[-1])[iterations].astype(float)
    at_mean = np.append(record.fitness, record.final_fitness)[iterations].astype(float)
    result = {"iterations": iterations.tolist(), "fitness_at_mean": at_mean.tolist(), "sigma": sigmas.tolist(),
              "samples": samples, "expected_fitness": None}
    if not np.any(sigmas > 0):
        return result
    try:
        optimizer = optimizers.resolve(record.optimizer["name"])
        spread = np.asarray([optimizer.coordinate_sigma(s, landscape.dimension) for s in sigmas])
    except (KeyError, ValueError):  # an optimizer this version does not know: its sigma as is
        spread = sigmas
    key = jax.random.key(seed)
    if landscape.pure_jax:
        noise, eval_key = _samples(key, (len(means), samples, landscape.dimension),
                                   jax.dtypes.canonicalize_dtype(means.dtype).name)
        values = _sampled_means(landscape.fitness_fn, means, spread.astype(means.dtype), noise, eval_key)
    else:
        noise = np.asarray(jax.random.normal(key, (len(means), samples, landscape.dimension)))
        values = np.asarray(landscape.fitness(means[:, None] + spread[:, None, None] * noise, key)).mean(axis=1)
    result["expected_fitness"] = np.asarray(values, dtype=float).tolist()
    return result


@functools.partial(jax.jit, static_argnames=("shape", "dtype"))
def _samples(key, shape, dtype):
    """(standard normals of ``shape``, the evaluation key) from ``key``: one program for every
    landscape, so that theirs hold no random number generator to compile."""
    noise_key, eval_key = jax.random.split(key)
    return jax.random.normal(noise_key, shape, dtype), eval_key


@functools.partial(jax.jit, static_argnames=("fitness_fn",))
def _sampled_means(fitness_fn, means, spread, noise, eval_key):
    """(P,) mean fitness of the samples ``means[p] + spread[p] * noise[p, s]`` over s."""
    return jnp.mean(fitness_fn(means[:, None] + spread[:, None, None] * noise, eval_key), axis=1)
