"""Paper-reproduction recipes, one module per paper, found by name.

A recipe module provides ``NAME``, ``TITLE``, ``ITERATIONS``, ``DEFAULT_SEEDS``,
``configurations()``, ``run_all(seeds, iterations, progress)``, ``write(results, out,
progress)`` and ``summarize(results)``; optionally ``EXTRAS``, the optional parts of sigmascope
it needs (``sigmascope.extras``).
"""

from __future__ import annotations

from types import ModuleType

from sigmascope.landscapes.registry import UnknownNameError
from sigmascope.recipes import (
    kurenkov2021,
    kurenkov2021_massspring,
    lehman2018,
    lehman2018_humanoid,
    maheswaranathan2019,
)

RECIPES: dict[str, ModuleType] = {
    module.NAME: module
    for module in (kurenkov2021, kurenkov2021_massspring, lehman2018, lehman2018_humanoid, maheswaranathan2019)
}


def get(name: str) -> ModuleType:
    try:
        return RECIPES[name]
    except KeyError:
        raise UnknownNameError("paper", name, sorted(RECIPES)) from None
