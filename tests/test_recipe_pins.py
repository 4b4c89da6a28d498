"""Every recipe's first iterations against the record checked in (tests/recipe_pins.py says how
they are run, reduced and compared, and why floats get a tolerance): a change that moves a
recipe's numbers shows in the commit that makes it."""

from __future__ import annotations

import pytest
import recipe_pins
from needed_tools import require

from sigmascope import recipes
from sigmascope.util import extras

# The recipes whose pins cost more than about 30 s of CPU on their own: zhang2020 compiles 12
# programs (46 s), zhang2020-mujoco runs DGS-ES's and ASEBO's hundreds of MuJoCo episodes per
# iteration, TRPO and PPO (47 s). The others take 5-27 s each.
SLOW = {"zhang2020", "zhang2020-mujoco"}


def test_every_recipe_is_pinned():
    assert set(recipe_pins.BUDGETS) == set(recipes.RECIPES)


@pytest.mark.parametrize("name", [pytest.param(name, marks=[pytest.mark.slow] if name in SLOW else [])
                                  for name in recipe_pins.BUDGETS])
def test_first_iterations_are_the_pinned_ones(name):
    lacking = [extra for extra in recipes.declared(name).extras if extras.missing(extra)]
    require(not lacking, f"the extras {', '.join(lacking)} of {name}", f"pip install 'sigmascope[{','.join(lacking)}]'")
    found = recipe_pins.differences(recipe_pins.load(name), recipe_pins.digest(recipe_pins.run(name)))
    assert not found, (
        f"{name}'s first iterations moved (seed {recipe_pins.SEED}, budget {recipe_pins.BUDGETS[name]}):\n  "
        + "\n  ".join(found)
        + f"\nIf the change is meant, write the pins again and say why in the commit's message:\n"
          f"  .venv/bin/python tests/recipe_pins.py --write {name}"
    )
