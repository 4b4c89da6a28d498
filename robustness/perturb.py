"""Perturbation studies: how good is the neighbourhood of a point in parameter space?

Lehman, Chen, Clune & Stanley (2018), "ES is more than just a traditional finite-difference
approximator", section 4: perturb a solution's parameters with Gaussian noise many times and
look at the distribution of the perturbed fitness. ES, which optimizes the expected fitness of
its search distribution, tends to end where that distribution stays high; methods that
optimize the fitness of one point need not.

A study draws N perturbations eps_i of scale sigma (parameter units) around theta and
evaluates theta itself and each theta + eps_i R times (for stochastic landscapes; a
deterministic one is evaluated once, whatever R says). Two scales:

- isotropic: eps_i = sigma z_i, z_i ~ N(0, I_n);
- per layer, relative (for policies, whose layers have different magnitudes): the parameter
  vector is cut into consecutive layers of the given sizes, and layer l gets
  eps_i,l = sigma rms(theta_l) z_i,l, rms the root mean square of the layer's own weights.
  A layer that is all zero (fresh biases) has no magnitude of its own and gets sigma itself.

Perturbation i is drawn from its own key (the study's key folded with i) and evaluation
(i, r) from its own key, the same for every (theta, sigma) pair, so a study is reproducible
from (landscape, theta, sigma, N, R, seed) alone and does not depend on how the work is
batched: a landscape outside JAX gets each point's key with the point
(``Landscape.fitness_per_point``), so its episodes (reset seeds, sensor noise) are not named by
their place in a batch that other runs share (issue 36). The perturbations themselves are
not kept (1000 copies of a 167k-parameter policy would be 670 MB); the seed regenerates them.
"""

from __future__ import annotations

import functools
import math
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape

CHUNK_ELEMENTS = 1 << 24  # parameters evaluated at once (16 M: 128 MB in float64)


class PrecisionWarning(UserWarning):
    """A study run in float32 (JAX without x64): its numbers are not the command line's."""


def _warn_without_x64() -> None:
    """The command line runs every study with JAX's x64 mode on; without it the perturbation
    directions are drawn and the policies evaluated in float32, so the same record scores other
    numbers. Say so rather than let two readings of one record disagree in silence."""
    if not jax.config.read("jax_enable_x64"):
        warnings.warn("this robustness study runs in float32 (JAX's x64 mode is off), so its perturbations and "
                      "scores differ from `sigmascope robustness` and `report`, which run in float64: call "
                      "jax.config.update('jax_enable_x64', True) first, before any JAX array is made",
                      PrecisionWarning, stacklevel=_callers_level())


def _callers_level() -> int:
    """The ``stacklevel`` of the first frame outside sigmascope, so that the warning names the
    user's own line (``robustness.study(...)`` in a notebook), not the module that checked."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_globals.get("__name__", "").startswith("sigmascope."):
        frame, level = frame.f_back, level + 1
    return level


class RobustnessError(ValueError):
    """A study that cannot be done as asked: bad sigma or counts, or non-finite fitness
    (``index``: which pair of a batched call, when known)."""

    index: int | None = None


@dataclass(frozen=True)
class PerturbationStudy:
    landscape: str
    theta: np.ndarray  # (n,) the unperturbed parameters
    sigma: float  # perturbation scale, parameter units (per-layer: relative to each layer's rms)
    scale: str  # "isotropic" or "per-layer"
    seed: int
    repeats: int  # evaluations per point actually made (1 for a deterministic landscape)
    unperturbed_values: np.ndarray  # (R,) fitness of theta, each repeat
    values: np.ndarray  # (N, R) fitness of theta + eps_i, each repeat

    @property
    def unperturbed(self) -> float:
        """Fitness of theta, averaged over the repeats."""
        return float(np.mean(self.unperturbed_values))

    @property
    def perturbed(self) -> np.ndarray:
        """(N,) fitness of each perturbation, averaged over the repeats."""
        return self.values.mean(axis=1)

    @property
    def perturbations(self) -> int:
        return int(self.values.shape[0])


def perturbation_study(
    landscape: Landscape,
    theta,
    sigma: float,
    perturbations: int = 1000,
    repeats: int = 1,
    seed: int = 0,
    layers: Sequence[int] | None = None,
) -> PerturbationStudy:
    """Evaluate theta and ``perturbations`` Gaussian perturbations of it (see the module).

    ``layers`` (sizes summing to n) switches to per-layer relative scale. Raises
    ``RobustnessError`` for sigma <= 0, counts below 1, a theta of the wrong shape, or any
    non-finite fitness (a study of NaNs has no meaning; the message says where they were).
    """
    return perturbation_studies(landscape, [theta], [sigma], perturbations, repeats, seed, layers)[0]


def perturbation_studies(
    landscape: Landscape,
    thetas,
    sigmas: Sequence[float],
    perturbations: int = 1000,
    repeats: int = 1,
    seed: int = 0,
    layers: Sequence[int] | None = None,
) -> list[PerturbationStudy]:
    """One study per (theta, sigma) pair, all in one batch: the same as calling
    ``perturbation_study`` for each pair with the same seed (the same directions z_i for every
    pair, and at perturbation i and repeat r the same episodes: common random numbers, so
    differences between runs are not noise in the draws), at the cost of one compiled call.
    Parameters are evaluated in JAX's default float precision (float64 with x64 on), whatever
    the records' dtype, so one program serves every run; without x64 a ``PrecisionWarning``
    says that the numbers are not the command line's."""
    _warn_without_x64()
    sigmas = [_check_sigma(s) for s in sigmas]
    for name, count in (("perturbations", perturbations), ("repeats", repeats)):
        if not isinstance(count, (int, np.integer)) or count < 1:
            raise RobustnessError(f"{name} must be an integer >= 1, got {count!r}")
    if not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise RobustnessError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    thetas = np.asarray(thetas, dtype=float)
    if thetas.ndim != 2 or thetas.shape[1] != landscape.dimension or len(thetas) != len(sigmas):
        raise RobustnessError(
            f"theta must have shape ({landscape.dimension},) for {landscape.name!r}, got {thetas.shape[1:]}"
        )
    if not np.all(np.isfinite(thetas)):
        raise RobustnessError("theta holds non-finite values")
    repeats = 1 if landscape.deterministic else int(repeats)
    scales = np.stack([_scales(theta, sigma, layers) for theta, sigma in zip(thetas, sigmas)])
    if landscape.pure_jax:
        values = _evaluate_in_chunks(landscape.fitness_fn, thetas, scales, int(seed), int(perturbations), repeats,
                                     landscape.deterministic)
    else:
        values = _evaluate_per_point(landscape, thetas, scales, int(seed), int(perturbations), repeats)
    values = values.astype(float)
    studies = []
    for index, (theta, sigma, rows) in enumerate(zip(thetas, sigmas, values)):
        try:
            _check_finite(landscape.name, rows)
        except RobustnessError as error:
            error.index = index  # which (theta, sigma) pair, for callers that batch many
            raise
        studies.append(PerturbationStudy(
            landscape=landscape.name,
            theta=theta,
            sigma=sigma,
            scale="isotropic" if layers is None else "per-layer",
            seed=int(seed),
            repeats=repeats,
            unperturbed_values=rows[0],
            values=rows[1:],
        ))
    return studies


def sigma_sweep(landscape: Landscape, theta, sigmas: Sequence[float], **study) -> list[PerturbationStudy]:
    """One study per sigma, same seed (so the same directions z_i at every scale)."""
    if len(sigmas) == 0:
        raise RobustnessError("a sigma sweep needs at least one sigma")
    return perturbation_studies(landscape, [theta] * len(sigmas), sigmas, **study)


# -- internals ---------------------------------------------------------------------------------


def _scales(theta: np.ndarray, sigma: float, layers: Sequence[int] | None) -> np.ndarray:
    """Per-coordinate standard deviation of the perturbation, (n,)."""
    if layers is None:
        return np.full(theta.shape, sigma, theta.dtype)
    sizes = [int(size) for size in layers]
    if any(size < 1 for size in sizes) or sum(sizes) != theta.size:
        raise RobustnessError(f"layer sizes {sizes} must be positive and sum to n = {theta.size}")
    pieces = []
    for piece in np.split(theta, np.cumsum(sizes)[:-1]):
        rms = float(np.sqrt(np.mean(piece.astype(float) ** 2)))
        pieces.append(np.full(piece.shape, sigma * (rms if rms > 0 else 1.0)))
    return np.concatenate(pieces).astype(theta.dtype)


def _noise(noise_key, count: int, theta):
    """(count, n) standard normals, row i from the study's key folded with i + 1 (in theta's
    dtype)."""
    keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(noise_key, jnp.arange(1, count + 1))
    return jax.vmap(lambda k: jax.random.normal(k, theta.shape, theta.dtype))(keys)


def _evaluate_in_chunks(fitness_fn, thetas, scales, seed, count, repeats, deterministic) -> np.ndarray:
    """``_evaluate`` over the thetas in chunks of at most ``CHUNK_ELEMENTS`` parameters in
    flight (a 1000-parameter landscape would otherwise hold gigabytes), every chunk the same
    size (the last one padded) so that one compiled program serves them all. The draws depend
    on the perturbation and repeat only, so chunking changes none of them (a landscape built on
    matrix products may still round differently in the last bits at another batch size)."""
    dtype = jax.dtypes.canonicalize_dtype(thetas.dtype).name
    noise, keys = _draws(np.uint32(seed), count, repeats, thetas.shape[1], dtype, deterministic)
    size = max(1, CHUNK_ELEMENTS // ((count + 1) * repeats * thetas.shape[1]))
    if len(thetas) <= size:
        return np.asarray(_evaluate(fitness_fn, thetas, scales, noise, keys))
    padded = -(-len(thetas) // size) * size
    pad = [(0, padded - len(thetas)), (0, 0)]
    thetas, scales = np.pad(thetas, pad, mode="edge"), np.pad(scales, pad, mode="edge")
    chunks = [np.asarray(_evaluate(fitness_fn, thetas[i:i + size], scales[i:i + size], noise, keys))
              for i in range(0, padded, size)]
    return np.concatenate(chunks)[: padded - pad[0][1]]


def _evaluate_per_point(landscape: Landscape, thetas, scales, seed: int, count: int, repeats: int) -> np.ndarray:
    """(K, count + 1, repeats) fitness through the landscape's own batched evaluator, every point
    of one repeat in one call, each point with its key (``Landscape.fitness_per_point``): the
    draws of the pure-JAX path (``_draws``), so evaluation (i, r) takes ``keys[i, r]`` in every
    run, and its episodes are the same alone or beside other runs' points (issue 36)."""
    dtype = jax.dtypes.canonicalize_dtype(np.float64).name  # float32 without x64, as theta is evaluated
    noise, keys = _draws(np.uint32(seed), count, repeats, thetas.shape[1], dtype, landscape.deterministic)
    noise, words = np.asarray(noise), np.asarray(jax.random.key_data(keys))  # words: (count + 1, repeats, w)
    points = np.concatenate([thetas[:, None], thetas[:, None] + scales[:, None] * noise[None]], axis=1)
    flat = points.reshape(-1, thetas.shape[1])
    values = [landscape.fitness_per_point(flat, np.tile(words[:, r], (len(thetas), 1))) for r in range(repeats)]
    return np.stack(values, axis=-1).reshape(len(thetas), count + 1, repeats)


def _study_keys(seed):
    """(noise key, evaluation key) of a study's seed."""
    keys = jax.random.split(jax.random.key(seed))
    return keys[0], keys[1]


@functools.partial(jax.jit, static_argnames=("count", "repeats", "dimension", "dtype", "deterministic"))
def _draws(seed, count, repeats, dimension, dtype, deterministic):
    """A study's random draws: (count, n) standard normals, row i the direction of
    perturbation i, and (count + 1, repeats) keys, key (i, r) for evaluation r of point i (row
    0 is theta itself). They depend on the seed and the sizes only, so one program serves every
    landscape of a dimension, and the landscapes' own programs hold no random number generator
    to compile (threefry is most of a small landscape's compile time). A deterministic
    landscape ignores its keys, so they are left as zeros: drawing them would cost this
    program's compilation a second generator."""
    noise_key, eval_key = _study_keys(seed)
    noise = _noise(noise_key, count, jnp.zeros(dimension, dtype))
    if deterministic:
        data = jax.random.key_data(eval_key)
        zeros = jnp.zeros((count + 1, repeats, *data.shape), data.dtype)
        return noise, jax.random.wrap_key_data(zeros, impl=jax.random.key_impl(eval_key))
    fold_all = jax.vmap(jax.random.fold_in, in_axes=(None, 0))
    row_keys = fold_all(eval_key, jnp.arange(count + 1))
    return noise, jax.vmap(lambda key: fold_all(key, jnp.arange(repeats)))(row_keys)


@functools.partial(jax.jit, static_argnames=("fitness_fn",))
def _evaluate(fitness_fn, thetas, scales, noise, keys):
    """(K, count + 1, repeats) fitness: for each of the K thetas, row 0 is theta itself and
    row i theta + scale * noise[i - 1]; evaluation (i, r) takes ``keys[i, r]``, the same for
    every theta. Compiled once per landscape function and shape."""

    def one_point(point, point_keys):
        return jax.vmap(lambda key: fitness_fn(point, key))(point_keys)

    def one_theta(theta, scale):
        points = jnp.concatenate([theta[None], theta + scale * noise])
        return jax.vmap(one_point)(points, keys)

    return jax.vmap(one_theta)(thetas, scales)


def _check_sigma(sigma) -> float:
    if not isinstance(sigma, (int, float, np.floating, np.integer)) or not math.isfinite(sigma) or sigma <= 0:
        raise RobustnessError(f"sigma must be a finite number > 0, got {sigma!r}")
    return float(sigma)


def _check_finite(name: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if not bad.any():
        return
    rows = np.flatnonzero(bad.any(axis=1))
    where = "the unperturbed point" if rows[0] == 0 else f"perturbation {rows[0] - 1}"
    raise RobustnessError(
        f"landscape {name!r} returned {int(bad.sum())} non-finite fitness value(s) "
        f"(NaN or infinite) in {len(rows)} of {values.shape[0]} points, first at {where}; "
        "a robustness score of such values would mean nothing"
    )
