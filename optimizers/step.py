"""One iteration, as both drivers take it: ask, evaluate the mean with the candidates, tell, and
the row the run record keeps.

The drivers differ only in how they call it. The ask/tell driver (``optimizers.loop``) runs it
once per iteration in Python, with jitted ``ask`` and ``tell`` and a backend's evaluator in
between (it may stop after ``propose``: the last step only measures the final mean). The fused
driver (``optimizers.fused``) traces it once inside ``lax.scan``, with ``ask`` and ``tell``
vmapped over runs. What iteration t records is defined here, once:

- ``mean``: the mean that was evaluated (before the update), ``sigma`` the spread it was
  sampled with, ``fitness`` the fitness at that mean;
- ``expected_fitness`` and ``nonfinite``: the population's, from ``tell``'s ``Info``;
- ``evaluations``: the cumulative count after the update.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np


class Proposal(NamedTuple):
    """An iteration asked and evaluated, not yet told."""

    state: Any  # the state after ask: what tell takes
    candidates: Any  # (P, n)
    fitness_at_mean: Any  # ()
    fitness: Any  # (P,)


class Row(NamedTuple):
    """What a run record keeps of one iteration (the drivers add the wall time)."""

    mean: Any
    sigma: Any
    fitness: Any
    expected_fitness: Any
    nonfinite: Any
    evaluations: Any


@dataclasses.dataclass(frozen=True)
class Step:
    """``ask(state, t) -> (candidates, state)``, ``evaluate(state, candidates, t) -> (fitness at
    the mean, fitness of the candidates)``, ``tell(state, candidates, fitness) -> (state, info)``
    and ``sigma_of(state)``: plain, jitted or vmapped, as the driver needs."""

    ask: Callable
    evaluate: Callable
    tell: Callable
    sigma_of: Callable

    def propose(self, state, t) -> Proposal:
        candidates, state = self.ask(state, t)
        at_mean, fitness = self.evaluate(state, candidates, t)
        return Proposal(state, candidates, at_mean, fitness)

    def advance(self, proposal: Proposal) -> tuple[Any, Row, Any]:
        """The state after ``tell``, the iteration's row, and ``tell``'s ``Info``."""
        told, info = self.tell(proposal.state, proposal.candidates, proposal.fitness)
        row = Row(
            mean=proposal.state.mean,
            sigma=self.sigma_of(proposal.state),
            fitness=proposal.fitness_at_mean,
            expected_fitness=info.expected_fitness,
            nonfinite=info.nonfinite,
            evaluations=told.evaluations,
        )
        return told, row, info

    def __call__(self, state, t) -> tuple[Any, Row, Proposal]:
        proposal = self.propose(state, t)
        told, row, _ = self.advance(proposal)
        return told, row, proposal


def finite_mean(fitness) -> float:
    """The mean of the finite values (NaN if none): the expected fitness of a population that
    a stateful engine must not be told (pycma's, past the last recorded generation)."""
    finite = np.asarray(fitness, dtype=float)
    finite = finite[np.isfinite(finite)]
    return float(finite.mean()) if finite.size else float("nan")
