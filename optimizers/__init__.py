"""Optimizers on one ask/tell interface, fused runners, and run records.

    >>> from sigmascope import landscapes, optimizers
    >>> es = optimizers.OpenES(sigma=0.16, learning_rate=0.01, shaping="none")
    >>> record = optimizers.run(es, landscapes.get("donut"), iterations=500, seed=0)
    >>> records = optimizers.run_fused(es, landscapes.get("donut"), 500, seeds=range(10))
    >>> trpo = optimizers.train(optimizers.TRPO(), landscapes.get("jax:CartPole-v1"), 20, seed=0)
"""

import importlib

from sigmascope.optimizers.records import RecordError, RunRecord, find_records
from sigmascope.optimizers.registry import exported, make, names, resolve

# Imported on first use (PEP 562): the algorithms and runners import JAX, and reading a run
# record (``sigmascope inspect``) or listing the optimizers needs none of it. The algorithms'
# classes come from the registry, where each is registered once.
_LAZY = {
    **exported(),
    "Info": "base", "Optimizer": "base", "OptimizerError": "base", "State": "base",
    "run_fused": "fused", "run": "loop", "train": "policy_gradient.train",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))  # tab completion sees the lazy names too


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
    "PPO",
    "OptimizerError",
    "RecordError",
    "RunRecord",
    "State",
    "SurrogateDescent",
    "TRPO",
    "find_records",
    "make",
    "names",
    "resolve",
    "run",
    "run_fused",
    "train",
]
