"""A landscape from a plain function, in one call: ``from_function(fn, dimension=...)``.

``fn`` maps parameters ``(..., n)`` to values ``(...)``. Written in JAX, it is traced once to
find out (``jax.eval_shape``), and the landscape is then pure JAX: runs of it fuse into one
compiled call. Written in numpy, the landscape runs ask/tell. A loss is minimized by giving
``maximize=False``: the landscape's fitness is then ``-fn`` (sigmascope always maximizes), and
its constants say so, in every record.

A module-level function (importable by its module and name) is also a reference: records of it
say where it lives, so that ``robustness``, ``report``, ``view`` and Ray workers make the same
landscape again. A lambda or a local function makes a landscape for this process only.
"""

from __future__ import annotations

import functools
import importlib
import json
import types
from collections.abc import Callable
from typing import Any

import numpy as np

from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.landscapes.trusted import trust
from sigmascope.util.files import canonical_json


def from_function(fn: Callable[[Any], Any], dimension: int, start=None, name: str | None = None, box=None,
                  maximize: bool = True, description: str | None = None) -> Landscape:
    """The landscape of ``fn`` over ``dimension`` parameters, starting at ``start`` (default the
    origin), fitness ``fn`` (``maximize``) or ``-fn`` (a loss); ``box`` ((lo, hi) per parameter)
    is a 2-D landscape's plotting box."""
    if not callable(fn):
        raise LandscapeError(f"from_function takes a function, got {type(fn).__name__}")
    if not isinstance(dimension, int) or dimension < 1:
        raise LandscapeError(f"dimension must be an integer >= 1, got {dimension!r}")
    start = tuple(float(v) for v in (np.zeros(dimension) if start is None else np.ravel(start)))
    if box is not None:  # plain floats: the record keeps it as JSON
        box = tuple((float(low), float(high)) for low, high in box)
    name = name or getattr(fn, "__name__", "function")
    pure_jax = _traces(fn, dimension)
    if not pure_jax:
        shape = np.shape(fn(np.zeros((3, dimension))))
        if shape != (3,):
            raise LandscapeError(f"the function must map parameters (..., {dimension}) to values (...); "
                                 f"a batch of 3 gave shape {shape}")
    sign = 1.0 if maximize else -1.0

    def fitness(thetas, key=None):
        if pure_jax:
            import jax.numpy as jnp

            return sign * fn(jnp.asarray(thetas))
        return sign * np.asarray(fn(np.asarray(thetas, dtype=float)), dtype=float)

    arguments = {"dimension": dimension, "start": list(start), "name": name,
                 "box": [list(b) for b in box] if box is not None else None, "maximize": bool(maximize),
                 "description": description}
    where = _importable(fn)
    if where:  # the user handed us this function: records of it may import it again
        trust(where)
    landscape = Landscape(
        name=name,
        description=description or f"{name}, a user's function ({'maximized' if maximize else 'minimized'})",
        dimension=dimension,
        start=start,
        fitness_fn=fitness,
        box=tuple(tuple(b) for b in box) if box is not None else None,
        pure_jax=pure_jax,
        constants={"objective": "fitness = fn" if maximize else "fn is a loss: fitness = -fn",
                   "function": where or "not importable (a lambda or a local function)", "pure_jax": pure_jax},
        reference={"spec": where, "function": True, "args": arguments} if where else None,
        rebuild=functools.partial(from_function, fn, **arguments) if where else None,
    )
    if not where:  # a lambda or a function of __main__ (a script, a notebook): this process's records find it
        _remember(landscape, fn)
    return landscape


# Landscapes of functions that cannot be imported again, by their config: what ``for_record``
# studies their records with in the process that made them, with the fingerprint of the
# function's code. The same code made again (a notebook cell run twice) replaces it; two
# different functions under one config make it ambiguous (a landscape of None), and their
# records are refused rather than studied with the wrong function.
MADE_HERE: dict[str, tuple[tuple, Landscape | None]] = {}


def made_here(config_key: str) -> Landscape | None:
    """The landscape this process made for ``config_key`` from a function that cannot be
    imported again, or None; one ``LandscapeError`` if two different functions made it."""
    fingerprint, landscape = MADE_HERE.get(config_key, ((), None))
    if fingerprint and landscape is None:
        name = json.loads(config_key).get("name")
        raise LandscapeError(f"two different functions made in this process share the landscape {name!r} and its "
                             "arguments, so its records cannot say which one they ran on: give each "
                             "from_function its own name=")
    return landscape


def _remember(landscape: Landscape, fn) -> None:
    key = canonical_json(landscape.config())
    fingerprint = _fingerprint(fn)
    known = MADE_HERE.get(key)
    ambiguous = known is not None and (known[1] is None or known[0] != fingerprint)
    MADE_HERE[key] = (fingerprint, None if ambiguous else landscape)


def _fingerprint(fn) -> tuple:
    """What tells two functions apart without their addresses: the bytecode, names and constants
    (nested code recursively) and the captured values; a callable object by its identity."""
    code = getattr(fn, "__code__", None)
    if not isinstance(code, types.CodeType):
        return ("object", type(fn).__qualname__, id(fn))

    def of(code) -> tuple:
        return (code.co_code, code.co_names,
                tuple(of(c) if isinstance(c, types.CodeType) else repr(c) for c in code.co_consts))

    def value(cell) -> str:
        try:
            return repr(cell.cell_contents)
        except ValueError:  # a cell not filled yet
            return "<empty>"

    captured = tuple(value(cell) for cell in (fn.__closure__ or ()))
    return ("function", of(code), captured, repr(getattr(fn, "__defaults__", None)))


def _traces(fn, dimension: int) -> bool:
    """Whether ``fn`` is a JAX function of a batch: it traces, and gives one value per row."""
    import jax

    try:
        shape = jax.eval_shape(fn, jax.ShapeDtypeStruct((3, dimension), jax.numpy.result_type(float))).shape
    except Exception:  # numpy code meets a tracer: not pure JAX, which is allowed
        return False
    if tuple(shape) != (3,):
        raise LandscapeError(f"the function must map parameters (..., {dimension}) to values (...); "
                             f"a batch of 3 gave shape {tuple(shape)}")
    return True


def _importable(fn) -> str | None:
    """``module:qualname`` when that names this very function (so a record can say where it is)."""
    module, qualname = getattr(fn, "__module__", None), getattr(fn, "__qualname__", "")
    if not module or "<" in qualname or module == "__main__":
        return None
    try:
        target = importlib.import_module(module)
        for part in qualname.split("."):
            target = getattr(target, part)
    except (ImportError, AttributeError):
        return None
    return f"{module}:{qualname}" if target is fn else None
