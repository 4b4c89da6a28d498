"""Optimizers by name, for the command line and for registry-driven tests: the one place a
built-in method is registered.

``CATALOG`` names each built-in optimizer's module, class and one-line description without
importing it: the algorithms import JAX, and ``sigmascope list`` should not wait for it. A
class is imported the first time it is resolved, and takes its description from here
(``Optimizer.__init_subclass__``); ``sigmascope.optimizers`` exports every class under its own
name from here too (``exported``). The policy-gradient baselines (trpo, ppo) are registered
beside the evolution strategies, as methods that ``orchestration`` hands to their own driver.
"""

from __future__ import annotations

import importlib

from sigmascope.util.names import UnknownNameError

# name -> (module under sigmascope.optimizers, class, description)
CATALOG = {
    "openai-es": ("es", "OpenES",
                  "OpenAI-ES (Salimans et al. 2017): fixed-sigma Gaussian, antithetic pairs, shaping"),
    "finite-difference": ("finite_diff", "FiniteDifference",
                          "finite-difference gradient ascent (Lehman et al. 2018), optional momentum"),
    "guided-es": ("guided_es", "GuidedES",
                  "Guided-ES (Maheswaranathan et al. 2019): ES in a subspace of surrogate gradients"),
    "dgs-es": ("dgs_es", "DGSES", "DGS-ES (Zhang et al. 2020): Gauss-Hermite smoothing along orthonormal directions"),
    "asebo": ("asebo", "ASEBO",
              "ASEBO (Choromanski et al. 2019): ES sensing an adaptive PCA subspace of past gradients"),
    "cma-es": ("cma_es", "CMAES", "CMA-ES via pycma (Hansen 2016), seeded without numpy's global state"),
    "ga": ("ga", "GeneticAlgorithm",
           "genetic algorithm (Petroski Such et al. 2017): truncation, Gaussian mutation, elitism"),
    "surrogate-descent": ("surrogate_descent", "SurrogateDescent",
                          "gradient ascent on the surrogate gradient alone (baseline)"),
    # Policy-gradient baselines: trained by their own driver (optimizers.policy_gradient.train)
    # on episodic landscapes, from batches of transitions, not by ask/tell.
    "trpo": ("policy_gradient.methods", "TRPO",
             "TRPO (Schulman et al. 2015) as OpenAI baselines' trpo_mpi runs it on MuJoCo (episodic landscapes)"),
    "ppo": ("policy_gradient.methods", "PPO",
            "PPO (Schulman et al. 2017), clipped objective, as OpenAI baselines' ppo2 (episodic landscapes)"),
}
POLICY_GRADIENT = ("ppo", "trpo")  # the CATALOG's methods that are not ask/tell optimizers

# Short names people type.
ALIASES = {"es": "openai-es", "fd": "finite-difference", "ges": "guided-es", "dgs": "dgs-es", "cma": "cma-es"}


def names(kind: str | None = None) -> list[str]:
    """Every registered method, or those of one ``kind``: "ask-tell" (the evolution strategies
    and the other ``Optimizer``s) or "policy-gradient" (trpo, ppo)."""
    if kind not in (None, "ask-tell", "policy-gradient"):
        raise ValueError(f"kind must be None, 'ask-tell' or 'policy-gradient', got {kind!r}")
    return sorted(name for name in CATALOG
                  if kind is None or (name in POLICY_GRADIENT) == (kind == "policy-gradient"))


def canonical(name: str) -> str:
    """The registered name of ``name`` (or of an alias); unknown names list the valid ones."""
    resolved = ALIASES.get(name, name)
    if resolved not in CATALOG:
        valid = names() + [f"{a} (= {c})" for a, c in sorted(ALIASES.items())]
        raise UnknownNameError("optimizer", name, valid)
    return resolved


def description(name: str) -> str:
    """The one-line description of an optimizer (or alias), without importing it."""
    return CATALOG[canonical(name)][2]


def resolve(name: str):
    """The optimizer class for ``name`` (or an alias); unknown names list the valid ones."""
    module, cls, _ = CATALOG[canonical(name)]
    return getattr(importlib.import_module(f"sigmascope.optimizers.{module}"), cls)


def exported() -> dict[str, str]:
    """Class name -> module under sigmascope.optimizers, of every registered method."""
    return {cls: module for module, cls, _ in CATALOG.values()}


def make(name: str, **hyperparameters):
    return resolve(name)(**hyperparameters)


def __getattr__(attribute: str):
    # OPTIMIZERS, every class by name, as it always was (importing them all: JAX).
    if attribute == "OPTIMIZERS":
        return {name: resolve(name) for name in CATALOG}
    raise AttributeError(f"module {__name__!r} has no attribute {attribute!r}")
