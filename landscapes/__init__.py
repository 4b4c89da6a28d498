"""Landscapes: everything that maps parameters to a fitness to be maximized.

    >>> from sigmascope import landscapes
    >>> donut = landscapes.get("donut")
    >>> donut.fitness([[0.3, 0.0]])

The registry finds landscapes by name and tag (``landscapes.names("synthetic")``); your own
come from a function (``landscapes.from_function``) or by reference (``landscapes.get``
with ``module:attribute``, ``gym:ENV_ID`` or an installed package's entry point). Opening a
record never imports code it names: a record of ``mytask:make`` is studied once you have named
that spec yourself (``landscapes.get("mytask:make")`` or ``landscapes.trust("mytask:make")``).
A policy trained elsewhere becomes a parameter vector with ``landscapes.flatten_policy``.
"""

import importlib

from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.landscapes.functions import from_function
from sigmascope.landscapes.registry import (
    UnknownNameError,
    describe,
    for_record,
    from_config,
    get,
    names,
    register,
    tags,
)
from sigmascope.landscapes.trusted import trust

# Imported on first use (PEP 562), so that listing and describing landscapes needs no JAX:
# the Lehman formulas, and the modules of the built-in tasks.
_LAZY = {"donut": "synthetic", "fleeting_peaks": "synthetic", "gradient_cliff": "synthetic",
         "gradient_gap": "synthetic", "narrowing_path": "synthetic", "flatten_policy": "flatten"}
_SUBMODULES = ("synthetic", "least_squares", "massspring", "mujoco", "gym_env", "jax_control", "classic_control",
               "catalog", "references", "trusted", "action_map", "arguments", "flatten")


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Landscape",
    "LandscapeError",
    "UnknownNameError",
    "describe",
    "donut",
    "flatten_policy",
    "fleeting_peaks",
    "for_record",
    "from_config",
    "from_function",
    "get",
    "gradient_cliff",
    "gradient_gap",
    "names",
    "narrowing_path",
    "register",
    "tags",
    "trust",
]
