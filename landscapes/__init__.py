"""Landscapes: everything that maps parameters to a fitness to be maximized.

    >>> from sigmascope import landscapes
    >>> donut = landscapes.get("donut")
    >>> donut.fitness([[0.3, 0.0]])

The registry finds landscapes by name and tag (``landscapes.names("synthetic")``); your own
come from a function (``landscapes.from_function``) or by reference (``landscapes.get``
with ``module:attribute``, ``gym:ENV_ID`` or an installed package's entry point).
"""

from sigmascope.landscapes import (
    least_squares,  # noqa: F401  (registers the Guided-ES demo)
    massspring,  # noqa: F401  (registers the mass-spring robot)
    mujoco,  # noqa: F401  (registers the MuJoCo tasks; the engine loads on first use)
    synthetic,  # noqa: F401  (registers the five Lehman landscapes)
)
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
from sigmascope.landscapes.synthetic import (
    donut,
    fleeting_peaks,
    gradient_cliff,
    gradient_gap,
    narrowing_path,
)

__all__ = [
    "Landscape",
    "LandscapeError",
    "UnknownNameError",
    "describe",
    "donut",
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
]
