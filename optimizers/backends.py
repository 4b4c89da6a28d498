"""Evaluation backends: who evaluates the population that ``ask`` proposes.

The ask/tell runner (``optimizers.loop.run``) hands every iteration's batch -- the mean first,
then the candidates -- to a backend's evaluator and gets the fitness back:

- ``LocalBackend`` (the default) evaluates in this process: one compiled call for a pure-JAX
  landscape, the landscape's own batching (MuJoCo's thread pool) otherwise.
- ``RayBackend`` (``optimizers.ray_backend``) spreads the batch over Ray actors, as Salimans
  et al. (2017), Algorithm 2.

Both give the same fitness for the same batch, bit for bit, so a run's record does not depend
on the backend (tests/test_ray_backend.py). A landscape that raises gives an ``EvaluationError``
naming the iteration and the position in the batch that failed, on either backend.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape, LandscapeError, Parts


class EvaluationError(LandscapeError):
    """The landscape raised while evaluating a batch; the message names which member."""


def member(position: int) -> str:
    """Batch position 0 is the mean; position i > 0 is candidate i - 1."""
    return "the mean" if position == 0 else f"candidate {position - 1}"


def evaluate_part(parts: Parts, context, thetas, first: int):
    """``parts.evaluate`` of batch positions ``first ..``; if it raises, evaluate them one by one
    to name the first that fails (a worker's error must say which candidate, not just that one did)."""
    try:
        return parts.evaluate(context, thetas, first)
    except Exception as error:  # the landscape's own error, whatever it is
        for offset in range(len(thetas)):
            try:
                parts.evaluate(context, thetas[offset:offset + 1], first + offset)
            except Exception as single:
                raise EvaluationError(f"{member(first + offset)} (batch position {first + offset}) raised "
                                      f"{type(single).__name__}: {single}") from single
        raise EvaluationError(f"positions {first}-{first + len(thetas) - 1} raised {type(error).__name__}: {error} "
                              "(none does alone)") from error


class Evaluator:
    """``evaluator(state, candidates, t) -> (fitness at the mean, fitness of the candidates)``.

    ``events`` lists what happened on the way (a Ray worker replaced), for the run record."""

    def __init__(self):
        self.events: list[dict[str, Any]] = []

    def describe(self) -> dict[str, Any]:
        raise NotImplementedError

    def __call__(self, state, candidates, t: int):
        raise NotImplementedError


class Backend:
    """Who evaluates: ``evaluator(landscape, eval_key, optimizer)`` gives the ask/tell driver its
    ``Evaluator``; a backend is a context manager that releases what it holds on ``close``."""

    name: str

    def evaluator(self, landscape: Landscape, eval_key, optimizer) -> Evaluator:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalBackend(Backend):
    """Evaluation in this process."""

    name = "local"

    def evaluator(self, landscape: Landscape, eval_key, optimizer) -> Evaluator:
        return _LocalEvaluator(landscape, eval_key)


class _LocalEvaluator(Evaluator):
    """The mean in one batch with the candidates, with the key ``fold_in(eval_key, t)``. For a
    pure-JAX landscape that is one compiled call per iteration: the eager concatenation, key
    folding and slicing it replaces cost more than the fitness itself (3 ms per iteration at
    n = 4801)."""

    def __init__(self, landscape: Landscape, eval_key):
        super().__init__()
        self.landscape, self.eval_key = landscape, eval_key

    def describe(self):
        return {"name": "local"}

    def __call__(self, state, candidates, t):
        landscape, mean = self.landscape, state.mean
        if landscape.pure_jax:
            return compiled_batch(landscape.fitness_fn, self.eval_key, mean, candidates, t)
        xp = np if isinstance(candidates, np.ndarray) else jnp
        batch = xp.concatenate([xp.asarray(mean)[None], candidates])
        key = _fold_in(self.eval_key, t)
        try:
            values = landscape.fitness(batch, key)
        except Exception as error:
            raise _located(landscape, batch, key, t, error) from error
        return values[0], values[1:]


def _located(landscape: Landscape, batch, key, t: int, error: Exception) -> EvaluationError:
    """The error of a whole batch, naming the member that raised (found part by part, which
    leaves a stateful landscape's state alone)."""
    if isinstance(error, EvaluationError):
        return EvaluationError(f"iteration {t}: {error}")
    try:
        parts = landscape.parts()
        context = parts.begin(key, len(batch))
        evaluate_part(parts, context, np.asarray(batch), 0)
    except EvaluationError as found:
        return EvaluationError(f"landscape {landscape.name!r}, iteration {t}: {found}")
    except LandscapeError:
        pass  # cannot be split: say what is known
    return EvaluationError(f"landscape {landscape.name!r}, iteration {t}: {type(error).__name__}: {error}")


_fold_in = jax.jit(jax.random.fold_in)


@functools.partial(jax.jit, static_argnums=0)
def compiled_batch(fitness_fn, eval_key, mean, candidates, t):
    """(fitness at the mean, of the candidates) of a pure-JAX landscape, as one program (the Ray
    backend's actor runs this very program, for the same roundings)."""
    values = fitness_fn(jnp.concatenate([mean[None], candidates]), jax.random.fold_in(eval_key, t))
    return values[0], values[1:]
