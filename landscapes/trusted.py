"""Which code a file may make sigmascope import: only what the user has named in this process.

Records, ``run.json`` and checkpoints are data from whoever sent them, and a landscape spec such
as ``module:attribute`` is code. So the specs that name code are imported for a file only once
the user has named them: on the command line (``--trust SPEC``, ``--landscape SPEC``), by
``landscapes.get(SPEC)``, ``landscapes.from_function(fn)`` or ``landscapes.trust(SPEC)``. Kept
apart from ``references`` (which makes landscapes) so that ``functions`` can trust what it is
handed without a circle of imports.

Where that code is looked for is here too: a spec's module is imported with the *app folder*
(``set_app_dir``; the command line's ``--app-dir``, by default the current folder) at the front
of ``sys.path``, for that import only, as uvicorn's and gunicorn's ``module:attr`` are: the
``mytask.py`` beside you is found although the ``sigmascope`` script's own folder, not yours, is
the first entry of its ``sys.path``. Only code the user named (or trusted) is imported at all, so
the folder never brings in code a file names.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
from collections.abc import Iterator
from pathlib import Path

from sigmascope.landscapes.base import LandscapeError

GYM, JAX, GYMNAX = "gym:", "jax:", "gymnax:"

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
    if spec.startswith((JAX, GYMNAX)):  # ids of environments we list: no module of the spec's
        return False
    if spec.startswith(GYM):
        return ":" in spec[len(GYM):]
    return ":" in spec


# The folder a spec's module is looked for in first; None: the current folder when it is imported.
_APP_DIR: list[Path | None] = [None]


def set_app_dir(folder) -> None:
    """Look for the modules of ``module:attribute`` specs in ``folder`` first, then on the Python
    path; None (the default) looks in the current folder."""
    _APP_DIR[0] = None if folder is None else Path(folder).resolve()


def app_dir() -> Path:
    """The folder a spec's module is looked for in first (absolute)."""
    return _APP_DIR[0] or Path.cwd()


@contextlib.contextmanager
def looked_up_in(folder) -> Iterator[None]:
    """``set_app_dir(folder)`` for the block, and the previous folder again after it (one command
    of ``cli.main``, which tests and notebooks call many times in one process)."""
    previous = _APP_DIR[0]
    set_app_dir(folder)
    try:
        yield
    finally:
        _APP_DIR[0] = previous


def import_user_module(module_name: str, spec: str, folder=None):
    """The module ``module_name`` of the user's ``spec``, imported with ``folder`` (default
    ``app_dir()``) at the front of ``sys.path`` for this import alone: the folder's own modules
    (and those they import as they load) are found first, and no other import of sigmascope's
    ever sees them. The spec's module found neither there nor on the path is one
    ``LandscapeError`` saying where it looked and how to look elsewhere."""
    folder = str(folder or app_dir())
    if module_name not in sys.modules:
        importlib.invalidate_caches()  # a module written since the interpreter began (a notebook's)
    sys.path.insert(0, folder)
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        missing = error.name or ""
        if not missing or not (module_name == missing or module_name.startswith(missing + ".")):
            raise  # a module the spec's module imports: its own error, as it is
        raise LandscapeError(f"the landscape reference {spec!r} does not import: ModuleNotFoundError: No module named "
                             f"{missing!r} in {folder} nor on the Python path (give the folder that holds it with "
                             "--app-dir DIR; in Python, landscapes.trusted.set_app_dir)") from None
    finally:
        if folder in sys.path:  # ours, or the same folder the module itself put there
            sys.path.remove(folder)
