"""How an optimizer declares its hyperparameters: each one a dataclass field made by
``hyperparameter``, which carries what the rest of sigmascope needs to know of it.

- ``help`` says what it means, in which units; the ``sigmascope run`` flags are generated from
  the declarations (``commands.hyperparameters``), so a new algorithm needs no hand-written flag.
- ``swept=True`` puts it in the state rather than in the description, so a fused run can vmap
  over it (``opt.init(theta0, seed, sigma=s)`` overrides the description's value). An
  algorithm's swept values other than the update rule's are its ``Params``, a NamedTuple
  generated from these flags (``params_type``), its fields in alphabetical order: the order a
  dict of them flattened in, which checkpoints keep.
- ``check`` refuses values that cannot work, with an ``OptimizerError`` that says what would
  (``check_positive``, ``check_nonnegative``, ``within``, ``integer``). A swept value is checked
  whenever a run sets it, and skipped while traced (the runners check the concrete values
  before compiling).

Checks across fields (an antithetic population must be even, radius > beta) stay in the
optimizer's ``__post_init__`` or ``check_hyperparameters``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax


class OptimizerError(ValueError):
    """A hyperparameter or call that cannot work; the message says what would."""


def is_traced(value: Any) -> bool:
    return isinstance(value, jax.core.Tracer)


def check_positive(name: str, value: Any) -> None:
    if is_traced(value):
        return
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise OptimizerError(f"{name} must be a finite number > 0, got {value!r}")


def check_nonnegative(name: str, value: Any) -> None:
    if is_traced(value):
        return
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise OptimizerError(f"{name} must be a finite number >= 0, got {value!r}")


def within(low: float, high: float, low_open: bool = False, high_open: bool = False) -> Callable:
    """A check that the value lies between ``low`` and ``high``, each end open or closed."""

    def check(name: str, value: Any) -> None:
        if is_traced(value):
            return
        v = float(value)
        if not ((low < v if low_open else low <= v) and (v < high if high_open else v <= high)):
            ends = ("(" if low_open else "[") + f"{low:g}, {high:g}" + (")" if high_open else "]")
            raise OptimizerError(f"{name} must lie in {ends}, got {value!r}")

    return check


def integer(least: int, even: bool = False, label: str = "") -> Callable:
    """A check that the value is an integer >= ``least`` (even, if asked); ``label`` names the
    paper's symbol or what the value counts, for the message."""

    def check(name: str, value: Any) -> None:
        if value is None:  # an integer that may be left to a default rule (CMA-ES's population)
            return
        if not isinstance(value, int) or isinstance(value, bool) or value < least or (even and value % 2):
            kind = "an even integer" if even else "an integer"
            raise OptimizerError(f"{name}{f' ({label})' if label else ''} must be {kind} >= {least}, got {value!r}")

    return check


def hyperparameter(default, help: str, flag: str | None = None, choices: tuple[str, ...] | None = None,
                   command_line: bool = True, swept: bool = False, check: Callable | None = None):
    """A hyperparameter of an optimizer: its default, what it means (with its units), and how the
    command line sets it: ``--name-with-dashes`` unless ``flag``, a choice among ``choices`` for
    a string, a switch for a bool; ``command_line=False`` keeps it to the Python API. ``swept``:
    it lives in the state and may differ per run of a fused call. ``check(name, value)`` raises
    ``OptimizerError`` for a value that cannot work (a string's ``choices`` are checked anyway)."""
    return dataclasses.field(default=default, metadata={"help": help, "flag": flag, "choices": choices,
                                                        "command_line": command_line, "swept": swept,
                                                        "check": check})


def population(default: int, help: str, even: bool = False):
    """The ``population_size`` hyperparameter (the ``--population`` flag) of an algorithm whose
    candidates per ask are that number, whatever the dimension: at least 2 (even for antithetic
    pairs). The base's ``population_size_for`` returns it."""
    return hyperparameter(default, help, flag="--population", check=integer(2, even=even))


def declared(cls) -> dict[str, dataclasses.Field]:
    """The hyperparameter fields of ``cls``, by name, while its class statement is being made
    (before ``dataclasses.dataclass`` has run on it): its bases' fields, then its own."""
    fields: dict[str, dataclasses.Field] = {}
    for base in reversed(cls.__mro__[1:]):
        if dataclasses.is_dataclass(base):
            fields.update({field.name: field for field in dataclasses.fields(base)})
    fields.update({name: value for name, value in vars(cls).items() if isinstance(value, dataclasses.Field)})
    return fields


def swept_names(cls, fields: dict[str, dataclasses.Field], update_rule: tuple[str, ...]) -> tuple[str, ...]:
    """The swept hyperparameters of ``cls``: those declared ``swept=True`` and those its bases
    sweep (a redeclared default stays swept), its own in declaration order, then the update
    rule's, of which an optimizer without one (``uses_update_rule`` false) sweeps none."""
    inherited = {name for base in cls.__mro__[1:] for name in getattr(base, "swept", ())}
    names = [name for name, field in fields.items() if field.metadata.get("swept") or name in inherited]
    own = [name for name in names if name not in update_rule]
    return (*own, *(name for name in names if name in update_rule and cls.uses_update_rule))


def params_type(cls, own: tuple[str, ...]) -> type:
    """The NamedTuple of an algorithm's own swept values as its state holds them (one per run in
    a fused call), fields in alphabetical order; a base's own type when the names are the same."""
    for base in cls.__mro__[1:]:
        inherited = getattr(base, "Params", None)
        if inherited is not None and list(inherited._fields) == sorted(own):
            return inherited
    params = NamedTuple(f"{cls.__name__}Params", [(name, Any) for name in sorted(own)])
    params.__qualname__ = f"{cls.__qualname__}.Params"  # pickled by reference as the class's attribute
    params.__module__ = cls.__module__
    params.__doc__ = f"{cls.__name__}'s swept hyperparameters as its state holds them (one per run in a fused call)."
    return params


def checks(cls) -> dict[str, tuple[tuple[str, ...] | None, Callable | None]]:
    """(choices, check) of each hyperparameter of the dataclass ``cls``: a redeclared default
    without a check of its own keeps its base's (Guided-ES's learning rate is still > 0)."""
    found: dict[str, tuple] = {}
    for klass in cls.__mro__:  # the class first, then its bases
        for name, field in vars(klass).get("__dataclass_fields__", {}).items():
            choices, check = found.get(name, (None, None))
            found[name] = (choices or field.metadata.get("choices"), check or field.metadata.get("check"))
    return found
