"""Optimizers on one ask/tell interface, fused runners, and run records.

    >>> from sigmascope import landscapes, optimizers
    >>> es = optimizers.OpenES(sigma=0.16, learning_rate=0.01, shaping="none")
    >>> record = optimizers.run(es, landscapes.get("donut"), iterations=500, seed=0)
    >>> records = optimizers.run_fused(es, landscapes.get("donut"), 500, seeds=range(10))
"""

from sigmascope.optimizers.asebo import ASEBO
from sigmascope.optimizers.base import Info, Optimizer, OptimizerError, State
from sigmascope.optimizers.cma_es import CMAES
from sigmascope.optimizers.dgs_es import DGSES
from sigmascope.optimizers.es import OpenES
from sigmascope.optimizers.finite_diff import FiniteDifference
from sigmascope.optimizers.fused import run_fused
from sigmascope.optimizers.ga import GeneticAlgorithm
from sigmascope.optimizers.guided_es import GuidedES
from sigmascope.optimizers.loop import run
from sigmascope.optimizers.records import RecordError, RunRecord, find_records
from sigmascope.optimizers.registry import make, names, resolve
from sigmascope.optimizers.surrogate_descent import SurrogateDescent

__all__ = [
    "ASEBO",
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
