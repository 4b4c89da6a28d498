"""The finite-difference gradient follower of Lehman, Chen, Clune & Stanley (2018), section 3:
plain fixed-step gradient ascent on a finite-difference estimate of grad f at a single point.

Central differences use 2n evaluations, g_i = (f(theta + eps e_i) - f(theta - eps e_i)) / (2 eps);
forward differences use n + 1, g_i = (f(theta + eps e_i) - f(theta)) / eps. The paper's
epsilon is 1e-7, which needs float64 (``jax.config.update("jax_enable_x64", True)``):
in float32 the differences would be pure rounding noise.

With ``momentum`` mu the update is the heavy-ball rule v <- mu v + g, theta <- theta + lr v,
as in the paper's Figure 6c/6f.

There is no search distribution: run records give sigma as 0 for this optimizer. A candidate
with non-finite fitness zeroes the gradient components it enters (no one-sided guess).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from sigmascope.optimizers.base import Optimizer, OptimizerError, check_positive, hyperparameter, is_traced

SCHEMES = ("central", "forward")


@dataclasses.dataclass(frozen=True)
class FiniteDifference(Optimizer):
    name: ClassVar[str] = "finite-difference"

    epsilon: float = hyperparameter(1e-7, "step (parameter units)", swept=True, check=check_positive)
    scheme: str = hyperparameter("central", "difference scheme", choices=SCHEMES)

    def population_size_for(self, dimension: int) -> int:
        return 2 * dimension if self.scheme == "central" else dimension + 1

    def parameter_dtype(self, dtype, epsilons=()):
        """float64 whenever some epsilon (the description's or a run's) is below 1e-4."""
        smallest = min([self.epsilon, *map(float, epsilons)])
        if smallest >= 1e-4 or dtype == jnp.float64:
            return dtype
        if not jax.config.read("jax_enable_x64"):
            raise OptimizerError(
                f"finite differences with epsilon {smallest:g} need float64; call "
                "jax.config.update('jax_enable_x64', True) first (the sigmascope CLI does)"
            )
        return jnp.float64

    def _as_parameters(self, theta0, values):
        theta = super()._as_parameters(theta0, values)
        epsilon = values["epsilon"]
        # A swept (traced) epsilon was already checked by the runner through parameter_dtype.
        epsilons = () if is_traced(epsilon) else (epsilon,)
        return theta.astype(self.parameter_dtype(theta.dtype, epsilons))

    def sample(self, state, key, guide):
        """theta +- epsilon e_i (central), or theta and theta + epsilon e_i (forward)."""
        dimension = state.mean.shape[0]
        steps = state.params.epsilon * jnp.eye(dimension, dtype=state.mean.dtype)
        if self.scheme == "central":
            candidates = jnp.concatenate([state.mean + steps, state.mean - steps])
        else:
            candidates = jnp.concatenate([state.mean[None], state.mean + steps])
        return candidates, ()

    def direction(self, state, candidates, fitness, finite):
        dimension = state.mean.shape[0]
        epsilon = state.params.epsilon
        if self.scheme == "central":
            plus, minus = fitness[:dimension], fitness[dimension:]
            usable = finite[:dimension] & finite[dimension:]
            gradient = (plus - minus) / (2 * epsilon)
        else:
            gradient = (fitness[1:] - fitness[0]) / epsilon
            usable = finite[1:] & finite[0]
        return jnp.where(usable, gradient, 0.0)
