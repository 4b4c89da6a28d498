"""A tagged registry of landscapes, found by name (as dm_control's suite finds tasks).

The built-in landscapes are declared in ``landscapes.catalog`` (their modules are imported
when one is made); others register a *factory* (a zero-argument callable returning a fresh
``Landscape``). Either way an expensive landscape (a MuJoCo model, a dataset) costs nothing
until it is asked for, and listing them imports none.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

from sigmascope.landscapes import functions, references
from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.landscapes.catalog import BUILT_IN
from sigmascope.util.files import canonical_json
from sigmascope.util.names import UnknownNameError  # re-exported: landscapes.UnknownNameError

_FACTORIES: dict[str, tuple[Callable[[], Landscape], frozenset[str], str]] = {}


def register(
    name: str, description: str, tags: set[str] | frozenset[str]
) -> Callable[[Callable[[], Landscape]], Callable[[], Landscape]]:
    """Decorator: register ``factory`` under ``name`` with ``tags`` and a one-line description."""

    def decorator(factory: Callable[[], Landscape]) -> Callable[[], Landscape]:
        if name in _FACTORIES or name in BUILT_IN:
            raise ValueError(f"landscape {name!r} registered twice")
        _FACTORIES[name] = (factory, frozenset(tags), description)
        return factory

    return decorator


def names(tag: str | None = None) -> list[str]:
    """Registered landscape names, sorted, optionally only those carrying ``tag``."""
    return sorted(n for n in [*BUILT_IN, *_FACTORIES] if tag is None or tag in _entry(n)[1])


def describe(name: str) -> str:
    """The one-line description of a registered landscape."""
    return _entry(name)[2]


def tags(name: str) -> frozenset[str]:
    return _entry(name)[1]


def get(name: str, args: dict | None = None) -> Landscape:
    """A fresh landscape by name, or by reference (``landscapes.references``: ``module:attribute``,
    ``gym:ENV_ID``, an installed package's entry point), made with ``args``; unknown names raise
    ``UnknownNameError`` listing the valid ones."""
    if name not in _FACTORIES and name not in BUILT_IN and (":" in name or name in references.entry_point_names()):
        return references.resolve(name, args)
    factory, registered_tags, _ = _entry(name)
    if args:
        raise LandscapeError(f"the built-in landscape {name!r} takes no arguments")
    landscape = factory()
    # ``rebuild``: other processes (Ray workers) make the same landscape by name.
    return dataclasses.replace(landscape, tags=landscape.tags | registered_tags,
                               rebuild=functools.partial(get, name))


def from_config(config: dict) -> Landscape:
    """The registered landscape a run record names (its ``landscape`` config), checked against
    the record: a record made with other constants is refused, not silently re-evaluated on
    different maths. Landscapes are shared between calls with the same config, so compiled
    functions of them are reused."""
    name = config.get("name") if isinstance(config, dict) else None
    if not isinstance(name, str):
        raise LandscapeError("the record names no landscape")
    key = canonical_json(config)
    made = functions.made_here(key)  # a lambda's or __main__'s function, made by this process
    if made is not None:
        return made
    if key not in _FROM_CONFIG:
        landscape = _with_recorded_rule(_made_again(config), config)
        if _without_tags(landscape.config()) != _without_tags(config):
            raise LandscapeError(
                f"the record's landscape {name!r} differs from the registered one "
                "(other constants, dimension or start): it was made by another version"
            )
        _FROM_CONFIG[key] = landscape
    return _FROM_CONFIG[key]


_FROM_CONFIG: dict[str, Landscape] = {}


def _with_recorded_rule(landscape: Landscape, config: dict) -> Landscape:
    """A landscape whose surrogate stepped with its run's own rule (Algorithm 2) as the record
    names it: the same fitness; its surrogate refuses to step, since the rule is the run's
    optimizer's (``Landscape.with_surrogate_rule``)."""
    constants = config.get("constants")
    name = constants.get("simulator_rule") if isinstance(constants, dict) else None
    if landscape.with_surrogate_rule is None or not isinstance(name, str):
        return landscape
    return landscape.for_rule(_refused_rule(name), name)


def _refused_rule(name: str):
    """An optax transformation that refuses to step: the surrogate of a record's landscape whose
    steps took the run's own rule, which only the run's optimizer can make again
    (``optimizers.run_setup.landscape_for``); its fitness is the registered one's."""
    import optax

    def refuse(*args, **kwargs):
        raise LandscapeError(f"this landscape's surrogate steps with its run's own rule ({name}); make it "
                             "again for that optimizer (optimizers.run_setup.landscape_for) to use it")

    return optax.GradientTransformation(refuse, refuse)


def _made_again(config: dict) -> Landscape:
    """The landscape of a record's config: by its reference, or by its built-in name."""
    if "reference" in config:
        return references.from_reference(config["reference"])
    if str(config.get("constants", {}).get("function", "")).startswith("not importable"):
        raise LandscapeError(f"the record's landscape {config['name']!r} was made from a function that cannot be "
                             "imported (a lambda or a local function): define it at module level to study its runs")
    if config["name"] not in BUILT_IN and config["name"] not in _FACTORIES:
        # A name that is not registered is never resolved as a reference: that is code a file names.
        raise UnknownNameError("landscape", config["name"], names())
    return get(config["name"])


def for_record(record) -> Landscape:
    """The landscape a run record ran on, as it was at the run's end: ``from_config`` of its
    landscape config, frozen at its ``landscape_state`` (observation statistics) if it has one.
    This is what every study, report and viewer of a record's solutions evaluates with."""
    landscape = from_config(record.landscape)
    final_mean = getattr(record, "arrays", {}).get("final_mean")
    if final_mean is not None and final_mean.shape != (landscape.dimension,):
        raise LandscapeError(f"the record's means have {final_mean.shape[-1] if final_mean.ndim else 0} parameters; "
                             f"its landscape {landscape.name!r} takes {landscape.dimension}")
    state = getattr(record, "landscape_state", None)
    if state is None:
        return landscape
    try:
        return landscape.frozen(state)
    except (KeyError, TypeError, ValueError) as error:
        raise LandscapeError(f"the record's landscape state cannot be restored ({error})") from None


def _without_tags(config: dict) -> str:
    """Configs as JSON, the way a record stores them (tuples as lists), without what is not
    maths: tags (labels) and the package version of a reference (an upgrade that changed the
    maths changes the constants, which are compared)."""
    config = {k: v for k, v in config.items() if k != "tags"}
    if isinstance(config.get("reference"), dict):
        config["reference"] = {k: v for k, v in config["reference"].items() if k != "version"}
    return canonical_json(config)


def _entry(name: str):
    """(factory, tags, description) of a built-in or registered landscape."""
    if name in BUILT_IN:
        entry = BUILT_IN[name]
        return entry.make, entry.tags, entry.description
    try:
        return _FACTORIES[name]
    except KeyError:
        raise UnknownNameError("landscape", name, names() + references.entry_point_names()) from None
