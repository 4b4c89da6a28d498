"""Optimizers on one ask/tell interface, fused runners, and run records.

    >>> import landscapes, optimizers
    >>> es = optimizers.OpenES(sigma=0.16, learning_rate=0.01, shaping="none")
    >>> record = optimizers.run(es, landscapes.get("donut"), iterations=500, seed=0)
    >>> records = optimizers.run_fused(es, landscapes.get("donut"), 500, seeds=range(10))
"""

from optimizers.base import Info, Optimizer, OptimizerError, State
from optimizers.cma_es import CMAES
from optimizers.dgs_es import DGSES
from optimizers.es import OpenES
from optimizers.finite_diff import FiniteDifference
from optimizers.ga import GeneticAlgorithm
from optimizers.guided_es import GuidedES
from optimizers.loop import run, run_fused
from optimizers.records import RecordError, RunRecord, find_records
from optimizers.registry import make, names, resolve
from optimizers.surrogate_descent import SurrogateDescent

__all__ = [
    "CMAES",
    "DGSES",
    "FiniteDifference",
    "GeneticAlgorithm",
    "GuidedES",
    "Info",
    "OpenES",
    "Optimizer",
    "OptimizerError",
    "RecordError",
    "RunRecord",
    "State",
    "SurrogateDescent",
    "find_records",
    "make",
    "names",
    "resolve",
    "run",
    "run_fused",
]
