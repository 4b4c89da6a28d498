"""The schema of a run record's ``record.json``: every field that sigmascope reads, with its type,
checked once when a record is loaded, before anything uses it.

A record may come from someone else, so its description is checked as a typed parser would:
``validate(header)`` returns ``None`` or the first problem, naming the field by its path
(``optimizer.sigma: expected a number or null, got a string``). Fields the schema does not name
(an optimizer's own hyperparameters, a runner's notes) may hold any JSON value; their size and
depth were bounded when the text was parsed (``sigmascope.util.files.parse_json``). The arrays'
descriptions are checked against the members by ``records`` itself.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

Rule = Callable[[Any, str], None]


class _Invalid(Exception):
    """One problem, at one field."""


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    return {int: "an integer", float: "a number", str: "a string", list: "a list", dict: "an object"}.get(
        type(value), type(value).__name__)


def _fail(where: str, expected: str, value: Any) -> None:
    raise _Invalid(f"{where}: expected {expected}, got {_kind(value)}")


def text(limit: int = 1_000) -> Rule:
    def rule(value, where):
        if not isinstance(value, str):
            _fail(where, "a string", value)
        if len(value) > limit:
            raise _Invalid(f"{where}: a string of {len(value)} characters, more than {limit}")
    return rule


def integer(low: int | None = None, high: int | None = None) -> Rule:
    def rule(value, where):
        if type(value) is not int:
            _fail(where, "an integer", value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise _Invalid(f"{where}: {value} is outside [{low}, {high}]")
    return rule


def number(value, where) -> None:
    """A JSON number (NaN and infinities are allowed: records write them, and readers take them)."""
    if type(value) not in (int, float):
        _fail(where, "a number", value)


def boolean(value, where) -> None:
    if not isinstance(value, bool):
        _fail(where, "true or false", value)


def any_json(value, where) -> None:
    """Anything ``parse_json`` made (already bounded)."""


def optional(rule: Rule) -> Rule:
    """``rule``, or null."""
    def checked(value, where):
        if value is not None:
            rule(value, where)
    return checked


def list_of(rule: Rule, length: int | None = None) -> Rule:
    def checked(value, where):
        if not isinstance(value, list):
            _fail(where, "a list", value)
        if length is not None and len(value) != length:
            raise _Invalid(f"{where}: expected {length} entries, got {len(value)}")
        for i, item in enumerate(value):
            rule(item, f"{where}[{i}]")
    return checked


def numbers(value, where) -> None:
    """A list of numbers, checked without a call per entry (a start point can be long)."""
    if not isinstance(value, list):
        _fail(where, "a list of numbers", value)
    for i, item in enumerate(value):
        if type(item) not in (int, float):
            _fail(f"{where}[{i}]", "a number", item)


def sha256(value, where) -> None:
    """A sha256 digest as 64 lowercase hex digits."""
    if not isinstance(value, str):
        _fail(where, "a sha256 digest", value)
    if not re.fullmatch("[0-9a-f]{64}", value):
        raise _Invalid(f"{where}: not a sha256 digest (64 hex digits), {shown(value)}")


def fields(required: dict[str, Rule], optional_fields: dict[str, Rule] | None = None) -> Rule:
    """An object with these fields (others may hold any JSON)."""
    optional_fields = optional_fields or {}

    def checked(value, where):
        if not isinstance(value, dict):
            _fail(where, "an object", value)
        for name, rule in required.items():
            if name not in value:
                raise _Invalid(f"{where}.{name}: missing")
            rule(value[name], f"{where}.{name}")
        for name, rule in optional_fields.items():
            if name in value:
                rule(value[name], f"{where}.{name}")
    return checked


REFERENCE = fields({"spec": text()}, {"args": optional(fields({})), "function": boolean, "entry_point": text(),
                                      "package": text(), "version": text()})
LANDSCAPE = fields({"name": text(200)}, {
    "dimension": integer(1, 2**40), "start": numbers, "box": optional(list_of(list_of(number, 2))),
    "deterministic": boolean, "tags": list_of(text(200)), "constants": optional(fields({})), "reference": REFERENCE,
})
OPTIMIZER = fields({"name": text(200)}, {
    "sigma": optional(number), "learning_rate": optional(number), "momentum": optional(number),
    "population_size": optional(integer(0)), "iterations": optional(integer(0)),
})
RUN = fields({}, {
    "runner": text(), "label": text(), "source": text(), "wall_time": any_json,
    "backend": fields({}, {"events": list_of(fields({"iteration": integer(), "event": text()}))}),
    "warm_start": fields({"source": text(), "sha256": sha256}),  # with the array start: `run --theta`
})
HEADER = fields(
    {"format": text(), "version": integer(), "landscape": LANDSCAPE, "optimizer": OPTIMIZER, "seed": integer(0),
     "final_fitness": optional(number), "final_expected_fitness": optional(number), "arrays": fields({})},
    {"run": RUN, "landscape_state": optional(fields({}))},
)


def validate(header: Any) -> str | None:
    """The first problem of ``header`` against the schema (the field's path and what is wrong),
    or None when it is a record's description."""
    return check(header, "record.json", HEADER) or unprintable(header, "record.json")


# Control characters (C0, DEL, C1) and lone surrogates: a terminal takes the first as commands
# (an ANSI or OSC escape in a label would rewrite what the user sees) and no output stream can
# encode the second. No record of ours holds either.
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\ud800-\udfff]")


def unprintable(value: Any, name: str) -> str | None:
    """The first string (key or value) of ``value`` that holds a control character or a lone
    surrogate, or None. Iterative: ``value`` is bounded in depth, but need not be shallow."""
    stack = [(value, name)]
    while stack:
        item, where = stack.pop()
        if isinstance(item, str):
            if _UNPRINTABLE.search(item):
                return f"{where}: a string with a control character or an unpaired surrogate, {shown(item)}"
        elif isinstance(item, dict):
            for key, entry in item.items():
                if _UNPRINTABLE.search(key):
                    return f"{where}: a key with a control character or an unpaired surrogate, {shown(key)}"
                stack.append((entry, f"{where}.{key}"))
        elif isinstance(item, list):
            stack.extend((entry, f"{where}[{i}]") for i, entry in enumerate(item)
                         if isinstance(entry, (str, list, dict)))
    return None


def check(value: Any, name: str, rule: Rule) -> str | None:
    """The first problem of ``value`` (called ``name``) against ``rule``, or None."""
    try:
        rule(value, name)
    except _Invalid as problem:
        return str(problem)
    return None


# The dtypes a record's arrays may have: numpy's names of the plain numbers (never an object or a
# structured dtype, and never a string numpy would parse as one).
DTYPES = {f"{kind}{size}" for kind, sizes in (("int", (8, 16, 32, 64)), ("uint", (8, 16, 32, 64)),
                                             ("float", (16, 32, 64))) for size in sizes} | {"bool"}


def array_problem(declared: dict) -> str | None:
    """What a loaded record must hold beyond arrays of shapes that fit together, because every
    reader relies on it: at least one iteration and one parameter, kept populations of at least
    one candidate, and iteration indices that are integers. ``declared``: name -> (shape, dtype)."""
    steps, dimension = declared["fitness"][0][0], declared["final_mean"][0][0]
    if steps < 1 or dimension < 1:
        return f"a record holds at least one iteration of at least one parameter, not {steps} of {dimension}"
    if "population" in declared and 0 in declared["population"][0][:2]:
        return f"kept populations must hold candidates, not {list(declared['population'][0])}"
    for name in ("mean_iterations", "population_iterations"):
        if name in declared and declared[name][1].kind not in "iu":
            return f"{name} are iteration numbers, not {declared[name][1]}"
    if "start" in declared and declared["start"][1].kind != "f":
        return f"start is a warm start's parameters, floats, not {declared['start'][1]}"
    return None


def warm_start_problem(run: dict, arrays) -> str | None:
    """A warm-started record has both ``run.warm_start`` and the array ``start``, a cold one
    neither (``arrays``: the names of the record's arrays)."""
    if ("warm_start" in run) != ("start" in arrays):
        have, lack = ("run.warm_start", "the array start") if "warm_start" in run else \
            ("the array start", "run.warm_start")
        return f"{have} without {lack}: a warm start is described by both"
    return None


def shown(value) -> str:
    """A value of a file, for a message: short, whatever it is."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
