"""Which code a file may make sigmascope import: only what the user has named in this process.

Records, ``run.json`` and checkpoints are data from whoever sent them, and a landscape spec such
as ``module:attribute`` is code. So the specs that name code are imported for a file only once
the user has named them: on the command line (``--trust SPEC``, ``--landscape SPEC``), by
``landscapes.get(SPEC)``, ``landscapes.from_function(fn)`` or ``landscapes.trust(SPEC)``. Kept
apart from ``references`` (which makes landscapes) so that ``functions`` can trust what it is
handed without a circle of imports.
"""

from __future__ import annotations

from sigmascope.landscapes.base import LandscapeError

GYM, JAX = "gym:", "jax:"

# The module:attribute specs the user has named in this process: the only code a record's
# reference may bring in (see the module's docstring).
_NAMED_BY_USER: set[str] = set()


def trust(spec: str) -> None:
    """Let records whose landscape is ``spec`` (``module:attribute``, or ``gym:module:ENV_ID``)
    import it: the user names the code, a file never does."""
    if not isinstance(spec, str) or not names_code(spec):
        raise LandscapeError(f"trust names a module:attribute (or gym:module:ENV_ID) spec, got {spec!r}")
    _NAMED_BY_USER.add(spec)


def trusted(spec: str) -> bool:
    """Whether a file may make ``spec``: it names no code, or code the user has named."""
    return not names_code(spec) or named(spec)


def named(spec: str) -> bool:
    """Whether the user has named ``spec`` in this process (for a function reference, which is
    code whatever its spec looks like)."""
    return spec in _NAMED_BY_USER


def names_code(spec: str) -> bool:
    """Whether making ``spec`` imports a module it names: ``module:attribute``, or a gym id of
    the form ``module:ENV_ID`` (gymnasium imports the module to register the environment)."""
    if spec.startswith(JAX):
        return False
    if spec.startswith(GYM):
        return ":" in spec[len(GYM):]
    return ":" in spec
