"""Optimizers by name, for the command line and for registry-driven tests."""

from __future__ import annotations

from sigmascope.names import UnknownNameError
from sigmascope.optimizers.asebo import ASEBO
from sigmascope.optimizers.base import Optimizer
from sigmascope.optimizers.cma_es import CMAES
from sigmascope.optimizers.dgs_es import DGSES
from sigmascope.optimizers.es import OpenES
from sigmascope.optimizers.finite_diff import FiniteDifference
from sigmascope.optimizers.ga import GeneticAlgorithm
from sigmascope.optimizers.guided_es import GuidedES
from sigmascope.optimizers.surrogate_descent import SurrogateDescent

OPTIMIZERS: dict[str, type[Optimizer]] = {
    cls.name: cls
    for cls in (OpenES, FiniteDifference, GuidedES, DGSES, ASEBO, CMAES, GeneticAlgorithm, SurrogateDescent)
}

# Short names people type.
ALIASES = {"es": OpenES.name, "fd": FiniteDifference.name, "ges": GuidedES.name, "dgs": DGSES.name, "cma": CMAES.name}


def names() -> list[str]:
    return sorted(OPTIMIZERS)


def resolve(name: str) -> type[Optimizer]:
    """The optimizer class for ``name`` (or an alias); unknown names list the valid ones."""
    canonical = ALIASES.get(name, name)
    try:
        return OPTIMIZERS[canonical]
    except KeyError:
        valid = names() + [f"{a} (= {c})" for a, c in sorted(ALIASES.items())]
        raise UnknownNameError("optimizer", name, valid) from None


def make(name: str, **hyperparameters) -> Optimizer:
    return resolve(name)(**hyperparameters)
