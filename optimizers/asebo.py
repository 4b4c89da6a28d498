"""ASEBO (Choromanski, Pacchiano, Parker-Holder, Tang & Sindhwani 2019), "From Complexity to
Simplicity: Adaptive ES-Active Subspaces for Blackbox Optimization", NeurIPS, Algorithm 1.

ES whose sensing directions adapt to the subspace the recent gradients live in. Each iteration:

1. Active subspace. The last m gradient estimates g_0 (newest) .. g_{m-1} are weighted by
   lambda^age (the paper's Cov_t = lambda Cov_{t-1} + (1 - lambda) g g^T, truncated to the
   buffer), and their uncentred covariance C = sum_a lambda^a g_a g_a^T is diagonalised. U
   (n x k) holds the top k eigenvectors, k the least number whose eigenvalues sum to at least
   ``explained_variance`` (epsilon, 0.995) of the trace. ``jnp.linalg.eigh`` takes the (m x m)
   Gram matrix G G^T when m <= n (cost m^2 n + m^3; U = G^T V / sqrt(eigenvalues)) and the
   (n x n) covariance otherwise (n^2 m + n^3): the same eigenvalues, whichever is cheaper.
2. Sensing directions, in antithetic pairs theta +- sigma d_i. For the first ``warmup``
   iterations (while the buffer fills) d_i ~ N(0, I): OpenAI-ES. Then each pair comes from the
   complement of U with probability p, else from U, and is renormalised so that |d_i| ~ chi(n)
   as Algorithm 1 renormalises its samples: from one z ~ N(0, I), d = |z| P z / |P z|, P = U U^T or
   I - U U^T. Both components then have E[d d^T] = (n/k) U U^T and (n/(n-k)) (I - U U^T), so
   the mixture's second moment is S = (1 - p) n/k U U^T + p n/(n-k) (I - U U^T).
3. Gradient estimate, mixture-corrected: with w the shaped fitness and N = P/2 pairs,

       g = 1 / (2 N sigma) * sum_i (w_i+ - w_i-) c_i d_i,
       c_i = k / ((1 - p) n) for a pair from U,  (n - k) / (p n) from the complement,  1 warm-up,

   i.e. S^{-1} applied to each direction (d_i lies in one part, so S^{-1} d_i = c_i d_i). With
   raw fitness g is then unbiased for the gradient on a quadratic, whatever p and U, and equal
   to OpenAI-ES's estimate in the warm-up. Each direction lies wholly in U or in its
   complement, so for a gradient wholly in U the complement's pairs add nothing and g has the
   noise of a k-dimensional ES (OpenAI-ES's grows with n).
4. Exploration: p <- a / (1 + a), clipped to [floor, 1 - floor] when used, with
   a = sqrt((n - k) / k) |g_perp| / |g_U|, g_U and g_perp the parts of the estimate from the
   pairs of U and of the complement (how much of the last estimate lies in each, the signal the
   paper adapts p from). This p minimises the estimator's variance
   k |grad_U|^2 / (1 - p) + (n - k) |grad_perp|^2 / p, and a gradient spread evenly over the
   space gives p = (n - k) / n, S = I: isotropic ES. The floor keeps either part from starving
   (with p = 0 the complement would never be sensed again). p is kept when a part had no pair
   (nothing was learnt of it); until the first estimate of the subspace phase, p = (n - k) / n.
5. An optax rule (``update``) steps along g: Adam by default, as in the authors' code.

Deviations from the paper, forced by fixed shapes or chosen for clarity:

- The paper takes n_t = k sensing directions per iteration (its adaptive sample count; d in
  the warm-up). Under jit the population is fixed: always P = ``population_size`` candidates;
  the subspace changes where they point, not how many there are (evosax does the same). The
  saving in evaluations the paper reports from sensing fewer directions is therefore not
  reproduced; what remains is the lower variance of each estimate.
- Cov_t is the decayed sum over the last m estimates, not over all of them; eigenvalues below
  (m + n) eps of the largest count as zero.
- p from the closed-form variance-optimal split above instead of the paper's exploration
  subroutine (its Algorithm 2, bandit-style). The authors' code (and evosax, clipped to
  [0, 1]) samples a Gaussian of covariance alpha / n I + (1 - alpha) / k U U^T instead, with
  alpha = |g_perp| / |g_U|.
- The estimate is corrected by S^{-1}; the paper's step 3 omits it and so estimates S grad f.
  ``normalize`` rescales g to length n before the update rule, as the authors' code and
  evosax do before Adam.

Units: sigma is the per-coordinate spread, as OpenAI-ES's (E|sigma d|^2 = n sigma^2);
explained_variance in (0, 1]; gradient_decay (lambda) in (0, 1] per iteration of age;
exploration_floor in (0, 1/2].
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers import updates
from sigmascope.optimizers.base import (
    Optimizer,
    State,
    check_positive,
    hyperparameter,
    integer,
    population,
    where_tree,
    within,
)
from sigmascope.optimizers.shaping import SHAPINGS


class ASEBOMemory(NamedTuple):
    gradients: jnp.ndarray  # (m, n) the last estimates, newest first
    count: jnp.ndarray  # rows that hold estimates (0..m)
    probability: jnp.ndarray  # p, of a pair from the complement; < 0 before the first adapted one


class ASEBOPending(NamedTuple):
    directions: jnp.ndarray  # (N, n) d_i: candidates theta + sigma d_i, then theta - sigma d_i
    scales: jnp.ndarray  # (N,) c_i, the S^{-1} factor of each pair
    complement: jnp.ndarray  # (N,) whether pair i was drawn from the complement of U
    rank: jnp.ndarray  # k of the subspace sampled (0: isotropic)


def active_subspace(gradients, weights, explained_variance):
    """(U (n, r) with the columns past k zeroed, k): the top principal directions of the rows of
    ``gradients`` (m, n) weighted by ``weights`` (m,), uncentred, that explain at least
    ``explained_variance`` of their weighted sum of squares; r = min(m, n), k = 0 if all are 0."""
    m, n = gradients.shape
    scaled = gradients * jnp.sqrt(weights)[:, None]
    if m <= n:  # the Gram matrix: m^2 n + m^3
        values, vectors = jnp.linalg.eigh(scaled @ scaled.T)
    else:  # the covariance: n^2 m + n^3
        values, basis = jnp.linalg.eigh(scaled.T @ scaled)
    values = jnp.maximum(values[::-1], 0.0)  # eigh sorts ascending
    usable = values > values[0] * (m + n) * jnp.finfo(values.dtype).eps
    if m <= n:
        basis = scaled.T @ vectors[:, ::-1] / jnp.sqrt(jnp.where(usable, values, 1.0))
    else:
        basis = basis[:, ::-1]
    cumulative = jnp.cumsum(values)
    needed = 1 + jnp.sum(cumulative < explained_variance * cumulative[-1])
    rank = jnp.where(cumulative[-1] > 0, jnp.minimum(needed, jnp.sum(usable)), 0).astype(jnp.int32)
    return basis * (jnp.arange(basis.shape[1]) < rank), rank


@dataclasses.dataclass(frozen=True)
class ASEBO(Optimizer):
    name: ClassVar[str] = "asebo"

    sigma: float = hyperparameter(0.1, "search distribution spread (parameter units)", swept=True,
                                  check=check_positive)
    population_size: int = population(100, "2 N candidates: N antithetic pairs", even=True)
    shaping: str = hyperparameter("z_score", "fitness shaping", choices=tuple(SHAPINGS))
    explained_variance: float = hyperparameter(
        0.995, "epsilon, the share of the gradient buffer's variance the active subspace explains, in (0, 1]",
        swept=True, check=within(0.0, 1.0, low_open=True))
    gradient_decay: float = hyperparameter(0.99, "lambda, the PCA weight of a gradient per iteration of age, in (0, 1]",
                                           swept=True, check=within(0.0, 1.0, low_open=True))
    history: int = hyperparameter(20, "m, the last gradient estimates kept for the PCA", check=integer(1, label="m"))
    warmup: int = hyperparameter(20, "l, the first iterations that sense isotropically (OpenAI-ES)",
                                 check=integer(0, label="l"))
    exploration_floor: float = hyperparameter(
        0.05, "least probability of a pair from the subspace's complement (and from the subspace), in (0, 0.5]",
        swept=True, check=within(0.0, 0.5, low_open=True))
    normalize: bool = hyperparameter(
        False, "rescale the estimate to length n before the update rule, as the authors' code and evosax do")
    learning_rate: float = hyperparameter(0.02, "step size of the update rule")
    update: str = hyperparameter("adam", "update rule", choices=updates.UPDATE_RULES)

    def start(self, theta, values):
        return ASEBOMemory(jnp.zeros((self.history, theta.shape[0]), theta.dtype), jnp.zeros((), jnp.int32),
                           jnp.asarray(-1.0, theta.dtype))

    def subspace(self, state: State):
        """(U (n, min(m, n)) with unused columns zeroed, k) of the state's gradient buffer; k = 0
        during the warm-up and while no estimate is nonzero."""
        memory = state.memory
        age = jnp.arange(self.history)
        weights = jnp.where(age < memory.count, state.params.gradient_decay ** age, 0.0)
        basis, rank = active_subspace(memory.gradients, weights, state.params.explained_variance)
        rank = jnp.where(state.iteration >= self.warmup, rank, 0)
        return basis * (rank > 0), rank

    def complement_probability(self, state: State, rank):
        """p, the probability that a pair of this iteration comes from the complement of U."""
        dimension = state.mean.shape[0]
        floor = state.params.exploration_floor
        stored = state.memory.probability
        isotropic = (dimension - rank) / dimension  # S = I
        p = jnp.clip(jnp.where(stored < 0, isotropic, stored), floor, 1.0 - floor)
        return jnp.where(rank < dimension, p, 0.0).astype(state.mean.dtype)  # no complement: none from it

    def sample(self, state, key, guide):
        """Steps 1 and 2: N antithetic pairs theta +- sigma d_i; pending: the d_i and their c_i."""
        dimension, dtype = state.mean.shape[0], state.mean.dtype
        pairs = self.population_size // 2
        basis, rank = self.subspace(state)
        p = self.complement_probability(state, rank)
        normal_key, mix_key = jax.random.split(key)
        z = jax.random.normal(normal_key, (pairs, dimension), dtype)
        complement = jax.random.uniform(mix_key, (pairs,), dtype) < p
        inside = (z @ basis) @ basis.T
        part = jnp.where(complement[:, None], z - inside, inside)
        length = jnp.linalg.norm(part, axis=1)
        renormalised = part * (jnp.linalg.norm(z, axis=1) / jnp.where(length > 0, length, 1.0))[:, None]
        subspace = rank > 0
        k, n = rank.astype(dtype), jnp.asarray(dimension, dtype)
        scales = jnp.where(complement, (n - k) / (jnp.where(p > 0, p, 1.0) * n), k / ((1.0 - p) * n))
        pending = ASEBOPending(
            directions=jnp.where(subspace, renormalised, z),
            scales=jnp.where(subspace, scales, 1.0),
            complement=complement & subspace,
            rank=rank,
        )
        eps = state.params.sigma * pending.directions
        return jnp.concatenate([state.mean + eps, state.mean - eps]), pending

    def _coefficients(self, state, fitness):
        """(w_i+ - w_i-) c_i / (2 N sigma): g is their combination of the directions."""
        pairs = self.population_size // 2
        shaped = SHAPINGS[self.shaping](fitness)
        return (shaped[:pairs] - shaped[pairs:]) * state.pending.scales / (2 * pairs * state.params.sigma)

    def direction(self, state, candidates, fitness, finite):
        """Step 3's estimate (rescaled if ``normalize``), and the memory of steps 1 and 4: the
        estimate before ``normalize`` joins the buffer, as in the authors' code, and p adapts to
        its split; a population with no finite fitness leaves both as they were."""
        coefficients = self._coefficients(state, fitness)
        gradient = coefficients @ state.pending.directions
        outside = jnp.where(state.pending.complement, coefficients, 0.0) @ state.pending.directions
        memory = ASEBOMemory(
            gradients=jnp.concatenate([gradient[None], state.memory.gradients[:-1]]),
            count=jnp.minimum(state.memory.count + 1, self.history),
            probability=self._adapted_probability(state, gradient - outside, outside),
        )
        memory = where_tree(jnp.any(finite), memory, state.memory)
        if not self.normalize:
            return gradient, memory
        return gradient * (state.mean.shape[0] / (jnp.linalg.norm(gradient) + 1e-8)), memory

    def _adapted_probability(self, state, inside, outside):
        """Step 4: the p that minimises the variance of the estimate, from its split."""
        dimension = state.mean.shape[0]
        rank = state.pending.rank.astype(state.mean.dtype)
        weighed_out = jnp.sqrt(dimension - rank) * jnp.linalg.norm(outside)
        weighed_in = jnp.sqrt(rank) * jnp.linalg.norm(inside)
        total = weighed_out + weighed_in
        drawn = state.pending.complement
        sensed = jnp.any(drawn) & jnp.any(~drawn)  # each part had a pair: both norms are estimates
        adapted = (rank > 0) & (rank < dimension) & sensed & (total > 0)
        return jnp.where(adapted, weighed_out / jnp.where(total > 0, total, 1.0), state.memory.probability)
