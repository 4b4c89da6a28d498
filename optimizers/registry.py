"""Optimizers by name, for the command line and for registry-driven tests: the one place a
built-in method is registered.

``CATALOG`` names each built-in optimizer's module, class and one-line description without
importing it: the algorithms import JAX, and ``sigmascope list`` should not wait for it. A
class is imported the first time it is resolved, and takes its description from here
(``Optimizer.__init_subclass__``); ``sigmascope.optimizers`` exports every class under its own
name from here too (``exported``). The policy-gradient baselines (trpo, ppo) are registered
beside the evolution strategies, as methods that ``orchestration`` hands to their own driver.

An installed package adds optimizers under the entry-point group ``sigmascope.optimizers``
(``[project.entry-points."sigmascope.optimizers"] one-plus-lambda = "mypkg.opt:OnePlusLambda"``):
each names an ``Optimizer`` subclass whose ``name`` is the entry point's. The entry points are
read only when asked for (``plugins``, for ``sigmascope list``; ``resolve`` of a name not built
in), never on ``import sigmascope``. A plug-in cannot take a built-in name or alias, and one that
does not load is one ``PluginError`` naming its package, which leaves the others listed.
"""

from __future__ import annotations

import importlib
import sys
from importlib import metadata

from sigmascope.util.names import UnknownNameError

ENTRY_POINTS = "sigmascope.optimizers"


class PluginError(ValueError):
    """An installed package's optimizer that cannot be used: one line naming the package."""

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
    """Every built-in method, or those of one ``kind``: "ask-tell" (the evolution strategies
    and the other ``Optimizer``s) or "policy-gradient" (trpo, ppo). Installed packages' are
    ``plugin_names``."""
    if kind not in (None, "ask-tell", "policy-gradient"):
        raise ValueError(f"kind must be None, 'ask-tell' or 'policy-gradient', got {kind!r}")
    return sorted(name for name in CATALOG
                  if kind is None or (name in POLICY_GRADIENT) == (kind == "policy-gradient"))


def canonical(name: str) -> str:
    """The registered name of ``name`` (or of an alias, or an installed package's optimizer);
    unknown names list the valid ones."""
    resolved = ALIASES.get(name, name)
    if resolved not in CATALOG and resolved not in _plugin_points():
        valid = names() + plugin_names() + [f"{a} (= {c})" for a, c in sorted(ALIASES.items())]
        raise UnknownNameError("optimizer", name, valid)
    return resolved


def description(name: str) -> str:
    """The one-line description of an optimizer (or alias), without importing a built-in one."""
    resolved = canonical(name)
    return CATALOG[resolved][2] if resolved in CATALOG else resolve(resolved).description


def resolve(name: str):
    """The optimizer class for ``name`` (or an alias, or an installed package's optimizer,
    loaded on first use); unknown names list the valid ones."""
    resolved = canonical(name)
    if resolved not in CATALOG:
        return _plugin(resolved)
    module, cls, _ = CATALOG[resolved]
    return getattr(importlib.import_module(f"sigmascope.optimizers.{module}"), cls)


def plugin_names() -> list[str]:
    """The optimizers installed packages register (``ENTRY_POINTS``), without loading them; a
    built-in name or alias among them is not one (it stays the built-in)."""
    return sorted(_plugin_points())


def plugins() -> tuple[dict[str, type], list[str]]:
    """Every installed package's optimizer, loaded: (name -> class, one line per plug-in that
    cannot be used: one taking a built-in name, or one that does not load)."""
    loaded, problems = {}, []
    for point in metadata.entry_points(group=ENTRY_POINTS):
        if point.name in CATALOG or point.name in ALIASES:
            problems.append(f"the optimizer {point.name!r} of {_package(point)} is not used: its name is a "
                            "built-in one's")
            continue
        try:
            loaded[point.name] = _plugin(point.name)
        except PluginError as error:
            problems.append(str(error))
    return loaded, problems


# The installed packages' optimizers loaded in this process, by name: their command-line flags
# are generated with the built-ins' (``OPTIMIZERS``).
_LOADED: dict[str, type] = {}


def _plugin_points() -> dict:
    """Entry point by name, of the plug-ins that do not take a built-in name or alias."""
    return {point.name: point for point in metadata.entry_points(group=ENTRY_POINTS)
            if point.name not in CATALOG and point.name not in ALIASES}


def _package(point) -> str:
    """The distribution an entry point comes from, for people: "mypkg 1.0"."""
    dist = getattr(point, "dist", None)
    return f"the package {dist.name} {dist.version}" if dist is not None else f"an installed package ({point.value})"


def _plugin(name: str):
    """The class of the installed optimizer ``name``, checked: an ``Optimizer`` named ``name``."""
    if name in _LOADED:
        return _LOADED[name]
    point = _plugin_points()[name]
    try:
        cls = point.load()
    except Exception as error:  # the package's own import error, whatever it is
        reason = (str(error).splitlines() or [""])[0]
        raise PluginError(f"the optimizer {name!r} of {_package(point)} does not load ({point.value}): "
                          f"{type(error).__name__}: {reason}") from None
    # An Optimizer subclass has imported the base; not importing it here keeps base -> registry one way.
    base = sys.modules.get("sigmascope.optimizers.base")
    if not (isinstance(cls, type) and base is not None and issubclass(cls, base.Optimizer)):
        raise PluginError(f"the optimizer {name!r} of {_package(point)} names {point.value}, which is not an "
                          "Optimizer subclass (sigmascope.optimizers.base.Optimizer)")
    if getattr(cls, "name", None) != name:
        raise PluginError(f"the optimizer {name!r} of {_package(point)} names {point.value}, whose name is "
                          f"{getattr(cls, 'name', None)!r}: the entry point and the class's name must agree")
    _LOADED[name] = cls
    return cls


def exported() -> dict[str, str]:
    """Class name -> module under sigmascope.optimizers, of every registered method."""
    return {cls: module for module, cls, _ in CATALOG.values()}


def make(name: str, **hyperparameters):
    return resolve(name)(**hyperparameters)


def __getattr__(attribute: str):
    # OPTIMIZERS, every class by name, as it always was (importing them all: JAX), and the
    # installed packages' optimizers loaded so far.
    if attribute == "OPTIMIZERS":
        return {**{name: resolve(name) for name in CATALOG}, **_LOADED}
    raise AttributeError(f"module {__name__!r} has no attribute {attribute!r}")
