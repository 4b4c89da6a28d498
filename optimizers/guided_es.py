"""Guided-ES (Maheswaranathan, Metz, Tucker, Choi & Sohl-Dickstein 2019), "Guided evolutionary
strategies: augmenting random search with surrogate gradients", as Kurenkov & Maksudov (2021)
use it with a differentiable simulator (their Algorithm 1).

Perturbations come from N(0, sigma^2 Sigma) with

    Sigma = alpha / n I + (1 - alpha) / k U U^T,

U an orthonormal basis (QR) of the last k surrogate gradients, sampled as
eps = sigma sqrt(alpha / n) z_n + sigma sqrt((1 - alpha) / k) U z_k. With P antithetic pairs
the gradient estimate is

    g = beta / (2 sigma^2 P) * sum_i eps_i (f(theta + eps_i) - f(theta - eps_i)),

and an optax rule takes the step (SGD at learning rate 0.2 in the paper's demo). Fitness is
maximized, so g is an ascent direction; the surrogate's sign does not matter (only its span).

Decisions the papers leave open (docs/optimizers.md):

- Before k gradients have been seen, U spans the ones seen so far (k_eff < k columns, and
  (1 - alpha) / k_eff weights them); with none, the whole perturbation is isotropic
  (eps = sigma sqrt(1 / n) z_n, alpha = 1): Guided-ES then is the paper's vanilla ES.
- A surrogate gradient that is NaN, infinite or all zero empties the buffer, as Kurenkov &
  Maksudov's reference does: a broken simulator step must not steer the search.
- Directions that are linearly dependent on earlier ones (QR pivot below 1e-10 of the largest)
  are left out of U rather than replaced by arbitrary directions.

Units: sigma is the perturbation's overall length (trace Sigma = 1, so E|eps|^2 = sigma^2),
not OpenAI-ES's per-coordinate spread; alpha in [0, 1]; beta scales the estimate (2 in the TF1
and Kurenkov code, 1 in the JAX demo).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers.base import Optimizer, check_positive, hyperparameter, integer, population, usable, within


class GuidedMemory(NamedTuple):
    gradients: jnp.ndarray  # (k, n) ring buffer, newest first
    count: jnp.ndarray  # how many rows hold gradients (0..k)


@dataclasses.dataclass(frozen=True)
class GuidedES(Optimizer):
    name: ClassVar[str] = "guided-es"
    uses_surrogate: ClassVar[bool] = True

    sigma: float = hyperparameter(0.1, "search distribution spread (parameter units)", swept=True,
                                  check=check_positive)
    alpha: float = hyperparameter(0.5, "weight of the full space against the guiding subspace, in [0, 1]",
                                  swept=True, check=within(0.0, 1.0))
    beta: float = hyperparameter(2.0, "scale of the gradient estimate", swept=True, check=check_positive)
    subspace: int = hyperparameter(1, "k, the recent surrogate gradients that span the guiding subspace",
                                   check=integer(1, label="k"))
    population_size: int = population(2, "2 P candidates: P antithetic pairs", even=True)
    learning_rate: float = hyperparameter(0.2, "step size of the update rule")

    @classmethod
    def coordinate_sigma(cls, sigma, dimension: int):
        return sigma / dimension**0.5  # sigma is the perturbation's whole length (trace Sigma = 1)

    def start(self, theta, values):
        return GuidedMemory(jnp.zeros((self.subspace, theta.shape[0]), theta.dtype), jnp.zeros((), jnp.int32))

    def remembered(self, memory: GuidedMemory, guide) -> GuidedMemory:
        """The buffer with ``guide`` pushed in front; emptied by an unusable one."""
        kept = usable(guide)
        pushed = jnp.concatenate([guide[None], memory.gradients[:-1]])
        return GuidedMemory(
            gradients=jnp.where(kept, pushed, jnp.zeros_like(pushed)),
            count=jnp.where(kept, jnp.minimum(memory.count + 1, self.subspace), 0),
        )

    def basis(self, memory: GuidedMemory):
        """(U (n, k) with unusable columns zeroed, number of usable columns)."""
        if self.subspace == 1:  # QR of one column is its normalization; LAPACK's costs 5 % of the demo
            norm = jnp.linalg.norm(memory.gradients[0])
            q = (memory.gradients[0] / jnp.where(norm > 0, norm, 1.0))[:, None]
            pivots = norm[None]
        else:
            q, r = jnp.linalg.qr(memory.gradients.T)  # (n, k), (k, k)
            pivots = jnp.abs(jnp.diagonal(r))
        filled = jnp.arange(self.subspace) < memory.count
        usable_columns = filled & (pivots > 1e-10 * jnp.max(jnp.where(filled, pivots, 0.0)))
        return q * usable_columns[None], jnp.sum(usable_columns)

    def sample(self, state, key, guide):
        """P antithetic pairs theta +- eps from the buffer with this ask's guide; pending: the eps."""
        memory = self.remembered(state.memory, guide)
        dimension = state.mean.shape[0]
        pairs = self.population_size // 2
        sigma, alpha = state.params.sigma, state.params.alpha
        basis, rank = self.basis(memory)
        full_key, sub_key = jax.random.split(key)
        z_full = jax.random.normal(full_key, (pairs, dimension), state.mean.dtype)
        z_sub = jax.random.normal(sub_key, (pairs, self.subspace), state.mean.dtype)
        guided = rank > 0
        # With no usable direction the whole covariance is isotropic (alpha -> 1).
        a = sigma * jnp.sqrt(jnp.where(guided, alpha, 1.0) / dimension)
        c = sigma * jnp.sqrt((1.0 - alpha) / jnp.maximum(rank, 1))
        eps = a * z_full + jnp.where(guided, c, 0.0) * (z_sub @ basis.T)
        return jnp.concatenate([state.mean + eps, state.mean - eps]), eps, memory

    def direction(self, state, candidates, fitness, finite):
        pairs = self.population_size // 2
        sigma, beta = state.params.sigma, state.params.beta
        difference = fitness[:pairs] - fitness[pairs:]
        return beta / (2 * sigma**2 * pairs) * (difference @ state.pending)
