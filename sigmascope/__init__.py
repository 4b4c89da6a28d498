"""sigmascope: see what evolution strategies really do.

One package, in layers that import one way (``docs/design.md``):

- ``sigmascope.landscapes``: everything that maps parameters to fitness (maximized);
- ``sigmascope.optimizers``: the algorithms (ask/tell and fused), runners and run records;
- ``sigmascope.robustness``: perturbation studies, robustness scores, statistics, reports;
- ``sigmascope.viewer``: the browser viewer and rerun recordings (extras ``viewer``, ``rerun``);
- ``sigmascope.hardware``: the physical pendulum, its emulator and driver (extra ``hardware``);
- ``sigmascope.cli`` and ``sigmascope.recipes``: the command line and the papers' recipes;
- ``sigmascope.util``: the ground floor every layer may use (names, extras, files, arrays, keys).

``import sigmascope`` is cheap: a subpackage is imported the first time it is used
(``sigmascope.landscapes.get("donut")``), so JAX starts only when something needs it.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("sigmascope")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

SUBPACKAGES = ("landscapes", "optimizers", "robustness", "viewer", "hardware", "recipes", "util")
__all__ = ["__version__", *SUBPACKAGES]


def __getattr__(name: str):
    # PEP 562: ``sigmascope.optimizers`` imports the subpackage on first use.
    if name in SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(SUBPACKAGES))
