"""Paper-reproduction recipes, one module per paper, found by name.

A recipe module provides ``NAME``, ``TITLE``, ``ITERATIONS``, ``DEFAULT_SEEDS``, ``REPORT`` (the
robustness study its report runs: ``robustness.report.build``'s keywords),
``configurations()``, ``work_units(seeds)``, ``run_all(seeds, iterations, progress)`` (with a
``backend`` keyword when it takes one, and ``full`` in all three when it has a ``--full``
variant), ``write(results, out, progress)`` and ``summarize(results)``, whose ``claims`` are the
paper's claims as its runs check them, each made by ``sigmascope.recipes.claims`` (an estimate,
its bootstrap interval, a test's p-value and a verdict; the report shows them).

What the command line must know before it imports a recipe (the recipes import JAX and MuJoCo,
``--help`` must not) is declared here, once, in ``RECIPES``: the unit of its budget, whether it
takes an evaluation backend, and the optional parts of sigmascope it needs. Adding a recipe is
one module and one line below.
"""

from __future__ import annotations

import dataclasses
import importlib
from types import ModuleType

from sigmascope.util.names import UnknownNameError


@dataclasses.dataclass(frozen=True)
class Recipe:
    name: str  # what `sigmascope reproduce NAME` takes
    module: str  # the module under sigmascope.recipes
    budget: str = "iterations"  # what --iterations counts
    takes_backend: bool = False  # ask/tell runs a backend (Ray) can spread; the others are compiled calls
    extras: tuple[str, ...] = ()  # optional parts it needs (sigmascope.util.extras), checked before any work
    # What --full runs instead of the default, scaled-down experiment ("": the recipe has no such
    # variant). A recipe that has one takes ``full`` in configurations, work_units and run_all.
    full: str = ""

    def load(self) -> ModuleType:
        return importlib.import_module(f"{__name__}.{self.module}")


RECIPES: dict[str, Recipe] = {
    recipe.name: recipe
    for recipe in (
        Recipe("kurenkov2021", "kurenkov2021", budget="real episodes per run", takes_backend=True,
               extras=("mujoco",)),
        Recipe("kurenkov2021-massspring", "kurenkov2021_massspring", budget="simulations per run"),
        Recipe("kurenkov2021-rig", "kurenkov2021_rig", budget="real episodes per run", extras=("mujoco", "hardware")),
        Recipe("lehman2018", "lehman2018"),
        Recipe("lehman2018-humanoid", "lehman2018_humanoid", takes_backend=True, extras=("mujoco",)),
        Recipe("maheswaranathan2019", "maheswaranathan2019"),
        Recipe("zhang2020", "zhang2020"),
        Recipe("zhang2020-mujoco", "zhang2020_mujoco", takes_backend=True, extras=("mujoco",),
               full="5 seeds, Hopper-v5 too, 400 iterations: for a Ray cluster"),
    )
}


def declared(name: str) -> Recipe:
    """The declaration of recipe ``name``; unknown names list the valid ones."""
    try:
        return RECIPES[name]
    except KeyError:
        raise UnknownNameError("paper", name, sorted(RECIPES)) from None


def get(name: str) -> ModuleType:
    """The recipe module of ``name``."""
    return declared(name).load()
