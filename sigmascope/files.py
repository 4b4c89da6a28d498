"""Writing files whole or not at all, the one canonical JSON form, and telling a JAX PRNG key
from an array (checkpoints store key leaves as their key data): what every layer shares.

``write_atomically`` serves run records, checkpoints, the command line's ``run.json`` and
``summary.json``, the rig's training checkpoint and the HTML report: a temporary file in the
same folder, written, fsynced and renamed over the target, then the folder fsynced, so a crash
leaves the old file or the new one, never half of one. Like ``extras``, this module imports
nothing of sigmascope's, so any layer may use it.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO


def write_atomically(path: Path, fill: Callable[[BinaryIO], Any], mode: int | None = None) -> Path:
    """Write ``path`` whole or not at all: ``fill(binary file)`` writes a temporary file in the
    same folder, which is fsynced and renamed over ``path``. ``mode``: the file's permissions
    (None keeps mkstemp's private 0600, for checkpoints; ``shared_mode()`` for what others read)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        if mode is not None:
            os.chmod(temporary, mode)
        with os.fdopen(descriptor, "wb") as handle:
            fill(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    _fsync_directory(path.parent)
    return path


def write_text(path: Path, text: str) -> Path:
    """``text`` (UTF-8) into ``path``, atomically, readable as the umask allows."""
    return write_atomically(path, lambda handle: handle.write(text.encode("utf-8")), mode=shared_mode())


def shared_mode() -> int:
    """The permissions a new file gets under the process's umask (0644 under the usual 022)."""
    current = os.umask(0)
    os.umask(current)
    return 0o666 & ~current


def canonical_json(value: Any) -> str:
    """One JSON text per value (keys sorted, anything unknown as its str): for comparing configs."""
    return json.dumps(value, sort_keys=True, default=str)


def is_prng_key(value: Any) -> bool:
    """Whether ``value`` is a typed JAX PRNG key (JAX is imported only for a value that has a dtype)."""
    if not hasattr(value, "dtype"):
        return False
    import jax

    return jax.dtypes.issubdtype(value.dtype, jax.dtypes.prng_key)


def _fsync_directory(folder: Path) -> None:
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)
