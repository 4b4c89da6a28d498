"""DGS-ES (Zhang, Tran & Zhang 2020), "Accelerating Reinforcement Learning with a
Directional-Gaussian-Smoothing Evolution Strategy", section 3 and Algorithm 1.

The fitness is smoothed along d orthonormal directions xi_i (rows of Xi), each with its own
radius sigma_i, and each directional derivative of the smoothing is a 1-D Gauss-Hermite
quadrature of order M (their eq. 12):

    D_i = 1 / (sqrt(pi) sigma_i) * sum_m w_m J(theta + sqrt(2) sigma_i v_m xi_i) sqrt(2) v_m,

assembled as grad = Xi^T (D_1, ..., D_d) (eq. 16): M d evaluations per iteration, all at
deterministic points. Because the quadrature is accurate for any sigma, the radius can be large
(r = 1 by default): the search is nonlocal. Adam (learning rate 0.1) takes the step, as in the
paper.

Random exploration (their section 3.2): when |grad| < gamma, Xi becomes the orthonormal (QR)
factor of I + dXi, dXi a random skew-symmetric matrix with entries uniform in (-alpha, alpha),
and every sigma_i is redrawn from U(r - beta, r + beta). Algorithm 1 writes Xi = I + dXi, which
is not orthonormal for alpha = 2; the QR factor is sigmascope's reading of "a random rotation".

The Gauss-Hermite rule is computed here by the Golub-Welsch eigenvalue method (tested against
``numpy.polynomial.hermite.hermgauss``). Defaults as in the paper: M 7, r 1, beta 0.2,
alpha 2, gamma 0.01.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.optimizers import updates
from sigmascope.optimizers.base import (
    Optimizer,
    OptimizerError,
    State,
    check_nonnegative,
    check_positive,
    hyperparameter,
    integer,
    is_traced,
    where_tree,
)


@functools.lru_cache(maxsize=16)
def gauss_hermite(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes v_m and weights w_m with sum_m w_m g(v_m) = integral of g(x) exp(-x^2) dx, exact
    for polynomials g of degree <= 2 M - 1 (Golub & Welsch 1969: eigen-decomposition of the
    Jacobi matrix of the physicists' Hermite polynomials). In D_i the integrand is
    J(...) v, so D_i is exact when J is a polynomial of degree <= 2 M - 2 along xi_i."""
    off_diagonal = np.sqrt(np.arange(1, order) / 2.0)
    jacobi = np.diag(off_diagonal, 1) + np.diag(off_diagonal, -1)
    nodes, vectors = np.linalg.eigh(jacobi)
    weights = math.sqrt(math.pi) * vectors[0] ** 2
    return nodes, weights


class DirectionalMemory(NamedTuple):
    directions: jnp.ndarray  # Xi (d, d), orthonormal rows
    radii: jnp.ndarray  # sigma_i (d,)


@dataclasses.dataclass(frozen=True)
class DGSES(Optimizer):
    name: ClassVar[str] = "dgs-es"

    order: int = hyperparameter(7, "M, Gauss-Hermite points per direction", check=integer(1, label="M"))
    radius: float = hyperparameter(1.0, "r, the mean smoothing radius (parameter units)", swept=True,
                                   check=check_positive)
    beta: float = hyperparameter(0.2, "radii are redrawn from U(r - beta, r + beta)", swept=True,
                                 check=check_nonnegative)
    alpha: float = hyperparameter(2.0, "bound of the random rotation's skew-symmetric entries", swept=True,
                                  check=check_nonnegative)
    gamma: float = hyperparameter(0.01, "gradient norm below which directions and radii are redrawn", swept=True,
                                  check=check_nonnegative)
    learning_rate: float = hyperparameter(0.1, "step size of the update rule")
    update: str = hyperparameter("adam", "update rule", choices=updates.UPDATE_RULES)

    def check_hyperparameters(self, values):
        super().check_hyperparameters(values)
        radius, beta = values.get("radius"), values.get("beta")
        if radius is not None and beta is not None and not is_traced(radius) and not is_traced(beta):
            if float(radius) - float(beta) <= 0:
                raise OptimizerError(f"radius - beta must be > 0, got {radius} - {beta}")

    def population_size_for(self, dimension: int) -> int:
        return self.order * dimension

    def sigma_of(self, state: State):
        return jnp.mean(state.memory.radii)

    def start(self, theta, values):
        # Algorithm 1, line 5: Xi = I and every sigma_i = r.
        dimension = theta.shape[0]
        radii = jnp.full((dimension,), values["radius"], theta.dtype)
        return DirectionalMemory(jnp.eye(dimension, dtype=theta.dtype), radii)

    def _nodes(self, dtype):
        nodes, weights = gauss_hermite(self.order)
        return jnp.asarray(nodes, dtype), jnp.asarray(weights, dtype)

    def sample(self, state, key, guide):
        """The M d quadrature points, deterministic given the memory; nothing pending."""
        nodes, _ = self._nodes(state.mean.dtype)
        directions, radii = state.memory
        # offsets[i, m] = sqrt(2) sigma_i v_m along xi_i: candidate (i, m) is row i * M + m.
        steps = math.sqrt(2.0) * radii[:, None] * nodes[None, :]
        candidates = state.mean + steps[:, :, None] * directions[:, None, :]
        return candidates.reshape(-1, state.mean.shape[0]), ()

    def direction(self, state, candidates, fitness, finite):
        """grad = Xi^T D (eq. 16), and the memory: redrawn when |grad| < gamma (section 3.2),
        as it is when no fitness was finite (grad is then 0, and the same points would be asked
        again)."""
        nodes, weights = self._nodes(state.mean.dtype)
        directions, radii = state.memory
        values = fitness.reshape(radii.shape[0], self.order)
        derivatives = (values * (weights * math.sqrt(2.0) * nodes)).sum(axis=1) / (math.sqrt(math.pi) * radii)
        gradient = directions.T @ derivatives
        stalled = jnp.linalg.norm(jnp.where(jnp.any(finite), gradient, 0.0)) < state.params.gamma
        # The key of the iteration this tell completes, apart from its sampling's (fold_in 1).
        key = jax.random.fold_in(jax.random.fold_in(state.key, state.iteration + 1), 1)
        return gradient, where_tree(stalled, self._perturbed(state, key), state.memory)

    def _perturbed(self, state, key) -> DirectionalMemory:
        dimension = state.mean.shape[0]
        dtype = state.mean.dtype
        rotation_key, radius_key = jax.random.split(key)
        alpha, beta, radius = state.params.alpha, state.params.beta, state.params.radius
        upper = jnp.triu(jax.random.uniform(rotation_key, (dimension, dimension), dtype, -1.0, 1.0), 1)
        skew = alpha * (upper - upper.T)
        directions, _ = jnp.linalg.qr(jnp.eye(dimension, dtype=dtype) + skew)
        radii = jax.random.uniform(radius_key, (dimension,), dtype, radius - beta, radius + beta)
        return DirectionalMemory(directions.T, radii)
