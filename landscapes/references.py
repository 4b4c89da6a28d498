"""Landscapes that are not built in, by reference: the user's own tasks, everywhere a name is
accepted (``landscapes.get``, ``sigmascope run --landscape``), and made again from the run
record by every command that reads one.

A landscape spec is one of

- a built-in name (``donut``; ``sigmascope list``), found in the registry;
- ``module:attribute``: a ``Landscape``, or a callable returning one, called with the spec's
  arguments (``--landscape-args JSON``); its module is looked for in the app folder first (the
  current folder, or ``--app-dir DIR``: ``trusted.set_app_dir``), then on the Python path;
- ``gym:ENV_ID``: a gymnasium environment with a policy (``landscapes.gym_env``; the arguments
  choose the policy and the episodes);
- ``jax:ENV_ID``: one of gymnasium's classic-control environments written in JAX
  (``landscapes.jax_control``), the same policy and fitness as ``gym:ENV_ID``, pure JAX, so
  that every seed and configuration of an experiment fuses into one compiled call;
- ``gymnax:ENV_ID``: the same on gymnax's own JAX environments (``landscapes.gymnax_env``; the
  gymnax extra);
- a name an installed package registers under the entry-point group ``sigmascope.landscapes``
  (in its pyproject: ``[project.entry-points."sigmascope.landscapes"] mytask =
  "mypkg.tasks:make"``), called like a ``module:attribute``.

What made the landscape is its ``reference`` (the spec, the arguments, and the package and its
version where there is one), which the run record keeps; ``rebuild`` makes the same landscape in
a Ray worker. A reference that no longer imports is one clear ``LandscapeError`` naming it.

Opening a record never imports code it names. Records are shared, and a ``module:attribute`` is
code: a record whose reference said ``os:system`` would run a shell command. So a reference read
from a file (``from_reference``) is made again only if it is a ``gym:``, ``jax:`` or ``gymnax:``
id of a registered environment, an installed package's entry point (code the user installed), or a
``module:attribute`` the user has named in this process: on the command line (``--landscape
SPEC``, ``--trust SPEC``), by ``landscapes.get(SPEC)``, ``landscapes.from_function(fn)`` or
``trust(SPEC)``. Anything else is one ``LandscapeError`` that says how to name it.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from importlib import metadata
from typing import Any

from sigmascope.landscapes import arguments
from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.landscapes.trusted import (
    GYM,
    GYMNAX,
    JAX,
    app_dir,
    import_user_module,
    named,
    names_code,
    trust,
    trusted,
)

ENTRY_POINTS = "sigmascope.landscapes"

def is_reference(spec: str) -> bool:
    """Whether ``spec`` names something other than a built-in landscape."""
    return ":" in spec or spec in entry_point_names()


def resolve(spec: str, args: dict | None = None) -> Landscape:
    """The landscape ``spec`` refers to, made with ``args``; its ``reference`` and ``rebuild`` set.
    The caller is the user (a flag, an API call): a ``module:attribute`` spec named here is
    trusted from then on, for the records made of it."""
    if isinstance(spec, str) and names_code(spec):
        trust(spec)
    return _resolved(spec, args)


def _resolved(spec: str, args: dict | None, folder: str | None = None) -> Landscape:
    """``spec`` made with ``args``, a module:attribute's module looked for in ``folder`` first
    (default the app folder, ``trusted.app_dir``), which ``rebuild`` keeps for a Ray worker."""
    args = dict(args or {})
    _check_json(spec, args)
    if spec.startswith((GYM, JAX, GYMNAX)):
        arguments.check(spec, args)  # the declared table of the kind (landscapes.arguments)
        from sigmascope.landscapes import gym_env, gymnax_env, jax_control

        make = {GYM: gym_env.make, JAX: jax_control.make, GYMNAX: gymnax_env.make}[spec[:spec.index(":") + 1]]
        landscape, reference = _call(make, spec, [spec.partition(":")[2]], args), {"spec": spec, "args": args}
    elif ":" in spec:
        folder = folder or str(app_dir())
        landscape = _call(_imported(spec, folder), spec, [], args)
        reference = {"spec": spec, "args": args, **_package(spec)}
    else:
        point = _entry_point(spec)
        reference = {"spec": spec, "args": args, "entry_point": point.value, **_package(point.value)}
        landscape = _call(_loaded(point), spec, [], args)
    return dataclasses.replace(landscape, reference=reference,
                               rebuild=functools.partial(_resolved, spec, args, folder))


def from_reference(reference: dict) -> Landscape:
    """A landscape made again from a run record's ``reference``: a file's word, so code it names
    is imported only if the user has named the same spec (``trust``)."""
    if not isinstance(reference, dict) or not isinstance(reference.get("spec"), str):
        raise LandscapeError("the record's landscape reference is not one sigmascope wrote")
    spec, args = reference["spec"], reference.get("args")
    if args is not None and not isinstance(args, dict):
        raise LandscapeError(f"the record's landscape reference {spec!r} has arguments that are not an object")
    function = reference.get("function")
    if function is not None and (function is not True or spec.startswith((GYM, JAX, GYMNAX)) or ":" not in spec):
        raise LandscapeError(f"the record's landscape reference {spec!r} is not one sigmascope wrote (a function "
                             "reference names module:function)")
    if not (named(spec) if function else trusted(spec)):
        raise LandscapeError(f"the record's landscape {spec!r} is code to import, and sigmascope imports code only "
                             f"when you name it: if you trust it, pass --trust {spec} (in Python, "
                             f"landscapes.trust({spec!r}))")
    if function:
        from sigmascope.landscapes.functions import from_function

        unknown = set(args or {}) - FUNCTION_ARGUMENTS
        if unknown:
            raise LandscapeError(f"the record's function landscape {spec!r} has arguments from_function does not "
                                 f"take: {', '.join(sorted(map(str, unknown)))}")
        dimension = (args or {}).get("dimension")
        if type(dimension) is not int or not 1 <= dimension <= MAX_FUNCTION_DIMENSION:
            raise LandscapeError(f"the record's function landscape {spec!r}: dimension must be an integer in "
                                 f"[1, {MAX_FUNCTION_DIMENSION}], got {dimension!r:.40}")
        try:
            return from_function(_imported(spec), **(args or {}))
        except (TypeError, ValueError) as error:  # the record's arguments do not fit from_function
            raise LandscapeError(f"the record's function landscape {spec!r} cannot be made again: {error}") from None
    if not spec.startswith((GYM, JAX, GYMNAX)) and ":" not in spec and spec not in entry_point_names():
        raise LandscapeError(f"the record's landscape reference {spec!r} is not an installed package's landscape "
                             "(install the package that provides it; a built-in landscape needs no reference)")
    return _resolved(spec, args)


# What a record of a from_function landscape keeps as its arguments.
FUNCTION_ARGUMENTS = {"dimension", "start", "name", "box", "maximize", "description"}
MAX_FUNCTION_DIMENSION = 2**24  # parameters: 128 MB of float64 start point, far beyond any record of ours


def entry_point_names() -> list[str]:
    return sorted(point.name for point in metadata.entry_points(group=ENTRY_POINTS))


def _entry_point(name: str):
    for point in metadata.entry_points(group=ENTRY_POINTS):
        if point.name == name:
            return point
    raise LandscapeError(f"no landscape {name!r}: not built in and no installed package registers it")


def _loaded(point):
    try:
        return point.load()
    except Exception as error:  # the package's own import error, whatever it is
        raise LandscapeError(f"the landscape {point.name!r} of an installed package ({point.value}) does not "
                             f"import: {type(error).__name__}: {error}") from None


def _imported(spec: str, folder: str | None = None):
    """The object ``module:attribute`` names (the attribute may be dotted: ``Class.method``), its
    module looked for in ``folder`` (default the app folder) first, then on the Python path."""
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise LandscapeError(f"a landscape reference looks like module:attribute, got {spec!r}")
    try:
        target = import_user_module(module_name, spec, folder)
    except LandscapeError:
        raise
    except Exception as error:  # the module's own import error, whatever it is
        raise LandscapeError(f"the landscape reference {spec!r} does not import: {type(error).__name__}: "
                             f"{error}") from None
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise LandscapeError(f"the landscape reference {spec!r}: {module_name} has no {attribute!r}")
        target = getattr(target, part)
    return target


def _call(target, spec: str, positional: list, args: dict) -> Landscape:
    """``target`` if it is a landscape (then without arguments), else ``target(*positional, **args)``."""
    if isinstance(target, Landscape):
        if args:
            raise LandscapeError(f"{spec!r} is a landscape, not a function of arguments: drop the arguments")
        return target
    if not callable(target):
        raise LandscapeError(f"{spec!r} is neither a Landscape nor a callable that returns one")
    _check_signature(target, spec, positional, args)
    try:
        made = target(*positional, **args)
    except LandscapeError:
        raise
    except TypeError as error:  # wrong arguments, or not a factory at all: the user's to fix
        raise LandscapeError(f"{spec!r} cannot be called with {args or 'no arguments'} ({error}); a reference "
                             "names a Landscape or a function that returns one (for a fitness function, use "
                             "landscapes.from_function)") from None
    if not isinstance(made, Landscape):
        raise LandscapeError(f"{spec!r} returned {_a(type(made).__name__)}, not a Landscape (for a fitness function "
                             "use landscapes.from_function)")
    return made


def _check_signature(target, spec: str, positional: list, args: dict) -> None:
    """An argument the factory does not take: one line naming it and the ones it takes (without
    the from_function hint, which is for a fitness function called as a factory: a missing
    argument, left to the call). A factory without a readable signature is left to its call."""
    import inspect

    try:
        parameters = list(inspect.signature(target).parameters.values())
    except (TypeError, ValueError):
        return
    if any(p.kind is p.VAR_KEYWORD for p in parameters):
        return
    taken = [p.name for p in parameters[len(positional):] if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    unknown = [name for name in args if name not in taken]
    if unknown:
        raise LandscapeError(f"{spec!r} takes no argument {unknown[0]!r}; it takes "
                             f"{', '.join(taken) or 'no arguments'}")


def _a(noun: str) -> str:
    """The noun with its indefinite article: "an int", "a list"."""
    return ("an " if noun[:1].lower() in "aeiou" else "a ") + noun


def _package(spec: str) -> dict[str, Any]:
    """The installed distribution that provides ``spec``'s top-level module, and its version."""
    top = spec.partition(":")[0].split(".")[0]
    for name in metadata.packages_distributions().get(top, []):
        return {"package": name, "version": metadata.version(name)}
    return {}


def _check_json(spec: str, args: dict) -> None:
    try:
        json.dumps(args, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise LandscapeError(f"the arguments of {spec!r} must be JSON (a record keeps them): {error}") from None
