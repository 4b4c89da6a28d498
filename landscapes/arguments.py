"""The arguments of each kind of landscape spec, declared once (``--landscape-args JSON``,
``landscapes.get(spec, args)``): name, JSON type, default, meaning and units. The same table
checks a spec's arguments before its landscape is made (``check``), lists them (``sigmascope
list gym:``) and is the table of docs/extending.md (``markdown``; the docs test compares them).

Checked for a flag's arguments and a record's alike: a record from someone else must not make a
billion-parameter policy or a billion episodes, and a typo gets the list of what is accepted,
not a ``TypeError`` from deep inside. Built-in landscapes take no arguments (their variants are
names of their own, ``sigmascope list``); a ``module:attribute`` or an installed package's
landscape takes its own function's keyword arguments, which sigmascope does not declare.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sigmascope.landscapes.base import LandscapeError

HIDDEN_WEIGHTS = 2**22  # between hidden layers: 4 million weights (32 MB), ten times Salimans' 256-256 humanoid
EPISODE_STEPS = 10**6  # environment steps of one evaluation (episodes x steps), a thousand humanoid episodes
DEFAULT_STEPS = 1000  # what an absent episode_steps counts as in that bound (gymnasium's usual TimeLimit)


@dataclass(frozen=True)
class Argument:
    """One keyword argument of a kind of landscape."""

    name: str
    type: str  # as it is written in JSON
    default: object  # what the landscape's ``make`` takes when the argument is absent
    meaning: str  # one line
    units: str  # "" when the value is a switch or a label
    accepts: Callable[[object], bool]
    expected: str  # what ``accepts`` accepts, for the error ("an integer in [1, 10000]")


def _count(low: int, high: int, optional: bool = False) -> tuple[Callable[[object], bool], str]:
    def check(value) -> bool:  # bool is an int in Python, never in JSON's sense
        return (optional and value is None) or (type(value) is int and low <= value <= high)
    return check, f"an integer in [{low}, {high}]" + (" or null" if optional else "")


def _widths(value) -> bool:
    return isinstance(value, (list, tuple)) and len(value) <= 8 and all(_count(1, 4096)[0](w) for w in value)


def _flag(value) -> bool:
    return isinstance(value, bool)


def _label(value) -> bool:
    return value is None or (isinstance(value, str) and len(value) <= 200)


FLAG = (_flag, "true or false")
# An int for hidden is refused, not read as one layer: a record keeps the arguments as given, and
# one spelling of each policy keeps records of the same policy equal.
WIDTHS = (_widths, "a list of at most 8 widths in [1, 4096] (e.g. [16] for one hidden layer of 16; [] is linear)")

SHARED = (
    Argument("hidden", "list of integers", [], "widths of the policy's tanh hidden layers, input side first; [] is a "
             "linear policy (docs/mujoco.md, the parameter layout)", "units per layer", *WIDTHS),
    Argument("episode_steps", "integer or null", None, "at most this many steps per episode; null: the "
             "environment's max_episode_steps", "environment steps", *_count(1, EPISODE_STEPS, optional=True)),
    Argument("episodes", "integer", 1, "episodes per evaluation of one parameter vector; the fitness is their mean "
             "return", "episodes", *_count(1, 10_000)),
    Argument("squash", "boolean", True, "tanh on the outputs of a Box-action policy before they are mapped onto the "
             "action bounds; false: mapped, then clipped (Discrete actions: the argmax either way)", "", *FLAG),
    Argument("name", "string or null", None, "the landscape's name in records and reports; null: the spec",
             "", _label, "a name (a string of at most 200 characters) or null"),
)
GYM_ARGUMENTS = SHARED + (
    Argument("normalize_observations", "boolean", False, "Salimans et al. (2017)'s running observation statistics, "
             "kept in the record as the landscape's state", "", *FLAG),
    Argument("threads", "integer or null", None, "threads stepping the episodes; null: SIGMASCOPE_THREADS, else 1 "
             "(results are the same for any count)", "threads", *_count(1, 256, optional=True)),
)
JAX_ARGUMENTS = SHARED + (
    Argument("scale_observations", "boolean", False, "observations mapped from the observation space's finite "
             "bounds onto [-1, 1] before the policy sees them (a fixed rescaling)", "", *FLAG),
)

# Spec prefix -> its arguments and what it is, in listing order. A kind added here is checked,
# listed and (tests/test_landscape_arguments.py) must be documented in docs/extending.md.
KINDS: dict[str, tuple[tuple[Argument, ...], str]] = {
    "gym:": (GYM_ARGUMENTS, "gym:ENV_ID, any gymnasium environment with a Box observation space"),
    "jax:": (JAX_ARGUMENTS, "jax:ENV_ID, gymnasium's classic control written in JAX"),
    "gymnax:": (JAX_ARGUMENTS, "gymnax:ENV_ID, gymnax's classic control (the gymnax extra), as jax:ENV_ID"),
}


def kind_of(spec: str) -> str | None:
    """The declared kind (``"gym:"``, ...) of ``spec``, or None (built-in, module:attribute)."""
    return next((prefix for prefix in KINDS if isinstance(spec, str) and spec.startswith(prefix)), None)


def declared(spec: str) -> tuple[Argument, ...]:
    kind = kind_of(spec)
    return KINDS[kind][0] if kind else ()


def check(spec: str, args: dict) -> None:
    """Refuse ``args`` of a declared kind's ``spec`` that it does not take, of the wrong type, or
    that ask for too large a policy or evaluation: one ``LandscapeError`` naming the argument,
    what it must be, and (for an unknown name) every accepted one."""
    accepted = {argument.name: argument for argument in declared(spec)}
    for name, value in args.items():
        if name not in accepted:
            raise LandscapeError(f"{spec!r} takes no argument {name!r}; it takes {', '.join(sorted(accepted))} "
                                 f"(sigmascope list {kind_of(spec)})")
        if not accepted[name].accepts(value):
            raise LandscapeError(f"{spec!r}: {name} must be {accepted[name].expected}, got {value!r:.80}")
    # Each value within bounds is not enough: the policy and the evaluation must be too.
    widths = list(args.get("hidden") or [])
    weights = sum(a * b for a, b in zip(widths, widths[1:]))
    if weights > HIDDEN_WEIGHTS:
        raise LandscapeError(f"{spec!r}: hidden layers {widths} hold {weights} weights between them, more than "
                             f"{HIDDEN_WEIGHTS}")
    steps = args.get("episodes", 1) * (args.get("episode_steps") or DEFAULT_STEPS)
    if steps > EPISODE_STEPS:
        raise LandscapeError(f"{spec!r}: episodes x episode_steps is {steps} environment steps per evaluation, more "
                             f"than {EPISODE_STEPS} (episode_steps counts as {DEFAULT_STEPS} when not given)")


def _shown(value) -> str:
    import json

    return json.dumps(value)


def lines(kind: str) -> list[str]:
    """``sigmascope list <kind>``: one line per argument of a declared kind."""
    arguments, what = KINDS[kind]
    rows = [f"{what}; --landscape-args JSON takes:"]
    for a in arguments:
        units = f" [{a.units}]" if a.units else ""
        rows.append(f"  {a.name:23s} {a.type:17s} default {_shown(a.default):6s} {a.meaning}{units}")
    return rows


def markdown(kind: str) -> str:
    """The table of ``kind``'s arguments as docs/extending.md shows it."""
    rows = ["| argument | type | default | units | meaning |", "|---|---|---|---|---|"]
    rows += [f"| `{a.name}` | {a.type} | `{_shown(a.default)}` | {a.units or '-'} | {a.meaning} |"
             for a in KINDS[kind][0]]
    return "\n".join(rows)

