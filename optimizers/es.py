"""OpenAI-ES (Salimans, Ho, Chen, Sidor & Sutskever 2017), "Evolution Strategies as a Scalable
Alternative to Reinforcement Learning", Algorithm 1 with antithetic ("mirrored") sampling.

The search distribution is an isotropic Gaussian N(theta, sigma^2 I) of *fixed* sigma. Each
iteration draws P candidates theta + sigma eps_i (pairs +eps, -eps when antithetic), each eps_i
a slice of the shared noise table (optimizers/noise.py, the paper's section 2.1), and
estimates the gradient of the expected (Gaussian-smoothed) fitness as

    g = 1 / (P sigma) * sum_i w_i eps_i,

with w_i the shaped fitness (``shaping``: ``none`` keeps the raw fitness and makes g an
unbiased estimate of grad E[f(theta + sigma eps)]; ``centered_ranks`` is Salimans' default;
``z_score`` standardises). Weight decay is L2 regularization in the units of Salimans' code
(``es_distributed/es.py`` steps its optimizer on -(sum_i w_i eps_i / P - l2coeff * theta)):
``weight_decay`` *is* its ``l2coeff`` (0.005 in its MuJoCo configurations), so g becomes

    g = 1 / (P sigma) * sum_i w_i eps_i - weight_decay * theta / sigma,

the starter's direction divided by sigma. Adam ignores that common factor, so with Adam at the
same learning rate the steps are the starter's; with SGD the learning rate absorbs 1/sigma. The
step is taken by an optax rule (SGD with optional momentum, or Adam as in the paper).

Units: sigma is in parameter units; the learning rate multiplies g; weight_decay is the
starter's l2coeff, per parameter unit.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
import numpy as np

from sigmascope.optimizers import noise
from sigmascope.optimizers.base import (
    Optimizer,
    OptimizerError,
    check_nonnegative,
    check_positive,
    hyperparameter,
    population,
)
from sigmascope.optimizers.shaping import SHAPINGS


@dataclasses.dataclass(frozen=True)
class OpenES(Optimizer):
    name: ClassVar[str] = "openai-es"

    sigma: float = hyperparameter(0.1, "search distribution spread (parameter units)", swept=True,
                                  check=check_positive)
    population_size: int = population(100, "candidates per iteration (even when antithetic)")
    # The papers' ES always mirrors its candidates: not a command-line choice.
    antithetic: bool = hyperparameter(True, "mirrored pairs of candidates", command_line=False)
    shaping: str = hyperparameter("centered_ranks", "fitness shaping", choices=tuple(SHAPINGS))
    weight_decay: float = hyperparameter(0.0, "L2 coefficient (Salimans 2017: 0.005)", swept=True,
                                         check=check_nonnegative)
    # None: sized from the parameter count (noise.table_size); a memory knob, not a search setting
    noise_table_size: int | None = hyperparameter(None, "noise table entries", command_line=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.antithetic and self.population_size % 2:
            raise OptimizerError(
                f"antithetic sampling needs an even population, got {self.population_size}"
            )

    def table_size(self, dimension: int) -> int:
        """Length of the noise table for ``dimension`` parameters (float32 entries)."""
        return self.noise_table_size or noise.table_size(dimension)

    def _as_parameters(self, theta0, values):
        theta = super()._as_parameters(theta0, values)
        if theta.shape[0] > self.table_size(theta.shape[0]):
            raise OptimizerError(
                f"noise table of {self.table_size(theta.shape[0])} numbers must be at least the dimension "
                f"{theta.shape[0]} (noise_table_size)"
            )
        return theta

    def sample(self, state, key, guide):
        """Candidates mean + sigma eps, eps the table's slices at hashed offsets (``key`` goes
        unused: the offsets hash the run's key and the iteration); pending: the eps."""
        dimension = state.mean.shape[0]
        table = noise.noise_table(self.table_size(dimension))
        draws = self.population_size // 2 if self.antithetic else self.population_size
        starts = noise.offsets(state.key, state.iteration, draws, table.shape[0] - dimension + 1)
        eps = noise.slices(table, starts, dimension, state.mean.dtype)
        if self.antithetic:
            eps = jnp.concatenate([eps, -eps])
        return noise.perturbed(state.mean, state.params.sigma, eps), eps

    def noise_draws(self, state):
        """Where the last ask's candidates lie in the noise table: (starts, signs), candidate i
        being ``noise.perturbed(mean, sigma, signs[i] * table[starts[i]:starts[i] + n])``. The Ray
        backend sends these instead of the candidates (Salimans et al. 2017, Algorithm 2)."""
        dimension = state.mean.shape[0]
        starts, signs = noise.draws(state.key, state.iteration, self.population_size,
                                    self.table_size(dimension) - dimension + 1, self.antithetic)
        return np.asarray(starts), np.asarray(signs)

    def direction(self, state, candidates, fitness, finite):
        weights = SHAPINGS[self.shaping](fitness)
        sigma = state.params.sigma
        gradient = weights @ state.pending / (self.population_size * sigma)
        # Salimans' starter steps on sum_i w_i eps_i / P - l2coeff * theta, its gradient not
        # divided by sigma; ours is, so the decay is too: weight_decay is the starter's l2coeff.
        return gradient - state.params.weight_decay * state.mean / sigma
