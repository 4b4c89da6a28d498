"""CMA-ES (Hansen & Ostermeier 2001; Hansen 2016, "The CMA Evolution Strategy: A Tutorial")
through pycma, the reference implementation, behind sigmascope's ask/tell.

Kurenkov & Maksudov (2021) use pycma with population 2P as their CMA-ES baseline. This wrapper:

- maximizes (pycma minimizes: it is told -fitness);
- honours the run's seed without touching numpy's global generator: pycma draws its normals
  from a ``numpy.random.Generator`` seeded with ``seed`` (its ``randn`` option), and its own
  ``seed`` option is set to NaN, which is what stops it from calling ``np.random.seed``;
- offers the separable (diagonal) variant for large n (``diagonal=True``: pycma's
  ``CMA_diagonal``, linear instead of quadratic cost in n);
- exposes the learning rate of the mean, c_m in Hansen's tutorial (``mean_learning_rate``:
  pycma's ``CMA_cmean``, 1 by default), which Kurenkov & Maksudov pass their run's learning
  rate into and search (log-uniform in [1e-4, 1]);
- applies sigmascope's non-finite policy (worst finite value of the population) before pycma
  sees the values, and writes no files (pycma's logging is off) nor reads any (its signals file
  is off);
- stops where pycma would: ``stopped(state)`` is pycma's ``es.stop()`` (tolfun, tolx,
  tolstagnation, tolflatfitness, tolconditioncov ...), which the ask/tell driver checks after every
  tell, so a run that has converged ends with its record rather than going on until sigma
  underflows and pycma's own assertions fail. The budget is the run's ``iterations``: pycma's
  ``maxiter`` and ``maxfevals`` are off.

pycma's state is a mutable Python object, so this optimizer is not pure JAX: it runs in the
ask/tell runner only (not fused, not jitted), and ``ask``/``tell`` advance the pycma object held
in the state (copy the state with ``copy.deepcopy`` to branch a run). So it writes ``init``,
``ask`` and ``tell`` itself, in numpy (the base's are JAX), with the base's non-finite policy
(``cleaned``). Sigma is pycma's step size, which CMA-ES adapts: records show it per iteration.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import ClassVar

import numpy as np

from sigmascope.optimizers.base import (
    Info,
    Optimizer,
    OptimizerError,
    State,
    check_positive,
    cleaned,
    hyperparameter,
    integer,
)


def _seed_words(seed):
    """An int seed as is; a JAX key (what the runners pass) as its integer words."""
    if isinstance(seed, (int, np.integer)):
        return int(seed)
    import jax

    return [int(word) for word in np.asarray(jax.random.key_data(seed)).reshape(-1)]


class _Engine:
    """The pycma object and the generator it samples from (held in ``State.memory``)."""

    def __init__(self, strategy, generator):
        self.strategy, self.generator = strategy, generator


@dataclasses.dataclass(frozen=True)
class CMAES(Optimizer):
    name: ClassVar[str] = "cma-es"
    uses_update_rule: ClassVar[bool] = False
    jittable: ClassVar[bool] = False

    sigma: float = hyperparameter(0.1, "initial step size (parameter units); CMA-ES adapts it", swept=True,
                                  check=check_positive)
    population_size: int | None = hyperparameter(None, "candidates per generation (default pycma's 4 + floor(3 ln n))",
                                                 flag="--population", check=integer(2))
    diagonal: bool = hyperparameter(False, "the separable (diagonal) variant, for many parameters")
    mean_learning_rate: float = hyperparameter(
        1.0, "c_m, the fraction of the way to the recombined mean (pycma's CMA_cmean)", check=check_positive)

    def population_size_for(self, dimension: int) -> int:
        if self.population_size is not None:
            return self.population_size
        return 4 + int(3 * math.log(dimension))

    def sigma_of(self, state: State):
        return np.asarray(state.memory.strategy.sigma, dtype=float)

    def stopped(self, state: State):
        """pycma's termination criteria that fired after the last tell (``es.stop()``: criterion
        -> threshold, e.g. ``{"tolfun": 1e-11}``), or None while it would go on."""
        strategy = state.memory.strategy
        if strategy.countiter == 0:
            return None
        return {str(name): _plain(value) for name, value in strategy.stop().items()} or None

    def init(self, theta0, seed, **overrides) -> State:
        import cma

        self.check_overrides(overrides)
        sigma = float(overrides.get("sigma", self.sigma))
        self.check_hyperparameters({"sigma": sigma})
        theta = np.asarray(theta0, dtype=float)
        if theta.ndim != 1 or theta.size == 0:
            raise OptimizerError(f"theta0 must be a non-empty vector, got shape {theta.shape}")
        generator = np.random.default_rng(_seed_words(seed))
        options = {
            "seed": np.nan,  # NaN: pycma leaves numpy's global generator alone
            "randn": lambda count, dimension: generator.standard_normal((count, dimension)),
            "popsize": self.population_size_for(theta.size),
            "CMA_diagonal": bool(self.diagonal),
            "CMA_cmean": float(self.mean_learning_rate),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "signals_filename": "",  # no file: pycma would read options from ./cma_signals.in in stop()
            "maxiter": math.inf,  # the budget is the run's iterations, not pycma's default
            "maxfevals": math.inf,
        }
        strategy = cma.CMAEvolutionStrategy(theta, sigma, options)
        return State(
            mean=np.array(strategy.mean, dtype=float),
            key=None,
            params=self.Params(sigma=sigma),
            update_state=(),
            pending=np.zeros((0, theta.size)),
            memory=_Engine(strategy, generator),
            iteration=0,
            evaluations=0,
            best_theta=theta.copy(),
            best_fitness=-np.inf,
        )

    def ask(self, state: State, surrogate_grad=None):
        if surrogate_grad is not None:
            raise OptimizerError(f"{self.name} does not use a surrogate gradient")
        with _pycma_refusals(self):
            candidates = np.asarray(state.memory.strategy.ask(), dtype=float)
        return candidates, state._replace(pending=candidates)

    def tell(self, state: State, candidates, fitness):
        candidates = np.asarray(candidates, dtype=float)
        fitness = np.asarray(fitness, dtype=float)
        size = self.population_size_for(state.mean.size)
        if candidates.shape != (size, state.mean.size) or fitness.shape != (size,):
            raise OptimizerError(
                f"cma-es expects {size} candidates of dimension {state.mean.size} and their fitness, "
                f"got {candidates.shape} and {fitness.shape}"
            )
        finite = np.isfinite(fitness)
        info_nan = not finite.any()
        if not info_nan:
            clean = cleaned(fitness, finite, np)
            with _pycma_refusals(self):
                state.memory.strategy.tell(list(candidates), list(-clean))
        ranked = np.where(finite, fitness, -np.inf)
        best = int(np.argmax(ranked))
        improved = ranked[best] > state.best_fitness
        info = Info(
            expected_fitness=float(fitness[finite].mean()) if not info_nan else math.nan,
            best_fitness=float(ranked[best]),
            nonfinite=int(size - finite.sum()),
            gradient_norm=0.0,
            skipped=info_nan,
        )
        state = state._replace(
            mean=np.array(state.memory.strategy.mean, dtype=float),
            iteration=state.iteration + 1,
            evaluations=state.evaluations + size,
            best_theta=candidates[best].copy() if improved else state.best_theta,
            best_fitness=float(ranked[best]) if improved else state.best_fitness,
        )
        return state, info


def _plain(value):
    """A value of pycma's stop dict (a float, an int, a list such as tolxstagnation's, None) as
    plain JSON, for the run record."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


@contextlib.contextmanager
def _pycma_refusals(optimizer: CMAES):
    """pycma's ValueErrors as OptimizerErrors: they come from settings pycma cannot work with
    (e.g. its selective mirroring at population 2 in thousands of dimensions), which the user
    chose and can change."""
    try:
        yield
    except ValueError as error:
        first = " ".join(str(error).split())[:200]
        raise OptimizerError(f"pycma refuses population_size={optimizer.population_size} here ({first}); "
                             "try a population of at least 4") from None
