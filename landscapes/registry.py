"""A tagged registry of landscapes, found by name (as dm_control's suite finds tasks).

Modules register a *factory* (a zero-argument callable returning a fresh ``Landscape``) so that
expensive landscapes (MuJoCo models, datasets) cost nothing until they are asked for.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from landscapes.base import Landscape


class UnknownNameError(KeyError):
    """A name that is not registered; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid: list[str]):
        self.kind, self.name, self.valid = kind, name, valid
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(valid)}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]


_FACTORIES: dict[str, tuple[Callable[[], Landscape], frozenset[str], str]] = {}


def register(
    name: str, description: str, tags: set[str] | frozenset[str]
) -> Callable[[Callable[[], Landscape]], Callable[[], Landscape]]:
    """Decorator: register ``factory`` under ``name`` with ``tags`` and a one-line description."""

    def decorator(factory: Callable[[], Landscape]) -> Callable[[], Landscape]:
        if name in _FACTORIES:
            raise ValueError(f"landscape {name!r} registered twice")
        _FACTORIES[name] = (factory, frozenset(tags), description)
        return factory

    return decorator


def names(tag: str | None = None) -> list[str]:
    """Registered landscape names, sorted, optionally only those carrying ``tag``."""
    return sorted(n for n, (_, tags, _) in _FACTORIES.items() if tag is None or tag in tags)


def describe(name: str) -> str:
    """The one-line description of a registered landscape."""
    return _entry(name)[2]


def tags(name: str) -> frozenset[str]:
    return _entry(name)[1]


def get(name: str) -> Landscape:
    """A fresh landscape by name; unknown names raise ``UnknownNameError`` listing valid ones."""
    factory, registered_tags, _ = _entry(name)
    landscape = factory()
    return dataclasses.replace(landscape, tags=landscape.tags | registered_tags)


def _entry(name: str):
    try:
        return _FACTORIES[name]
    except KeyError:
        raise UnknownNameError("landscape", name, names()) from None
