"""Writing files whole or not at all, reading files from someone else within bounds, and the
one canonical JSON form: what every layer shares.

``write_atomically`` serves run records, checkpoints, the command line's ``run.json`` and
``summary.json``, the rig's training checkpoint, the HTML report, ``robustness --out``'s JSON
and the static PNG figures: a temporary file in the same folder, written, fsynced and renamed
over the target, then the folder fsynced, so a crash or a Ctrl-C leaves the old file or the new
one, never half of one. ``write_atomically_by_name`` does the same for a writer that needs a file
name (rerun recordings). Like ``extras``, this module imports
nothing of sigmascope's, so any layer may use it.

Records, checkpoints and ``--theta`` files may come from someone else, so ``read_npz``,
``read_npy`` and ``parse_json`` bound what they read before they read it: a member's declared
size against a fixed cap (and the expected shape, where the caller knows it), its compressed
size against the file, and a ``.npy`` header's shape and dtype against the bytes that follow it.
A zip bomb (a 2 MB member that inflates to 2 GB) or a JSON text of millions of empty lists is
refused with a ``RefusedFile`` before any of it is held in memory.
"""

from __future__ import annotations

import glob
import json
import math
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

ARRAY_CAP = 4 * 2**30  # bytes of one array member, whatever the file says: no run of ours comes near it
JSON_CAP = 256 * 2**20  # bytes of one JSON member (a record's description: its config and start point)
JSON_DEPTH = 64  # nesting of objects and lists; a record's deepest is under 10
JSON_CONTAINERS = 100_000  # objects, lists and strings together; a start point is one list of numbers
# Values (numbers and the rest, counted by their commas): 32 bytes of memory each, as Python
# floats in a list, for 2-4 bytes of text. A record keeps its start point (n numbers, twice for
# a from_function landscape), so this is what bounds n: 4 million parameters.
JSON_VALUES = 8_000_000
MEMBERS_CAP = 1_000  # members of one .npz: a record has at most 13, a checkpoint a few dozen


class RefusedFile(ValueError):
    """A file (or one of its members) refused before its data was read: it is not what it claims,
    or claims more than it can hold. The message names the member, not the file: callers add it."""


def write_atomically(path: Path, fill: Callable[[BinaryIO], Any], mode: int | None = None) -> Path:
    """Write ``path`` whole or not at all: ``fill(binary file)`` writes a temporary file in the
    same folder, which is fsynced and renamed over ``path``. ``mode``: the file's permissions
    (None keeps mkstemp's private 0600, for checkpoints; ``shared_mode()`` for what others read)."""
    def by_name(temporary: Path) -> None:
        with open(temporary, "wb") as handle:
            fill(handle)

    return write_atomically_by_name(path, by_name, mode)


def write_atomically_by_name(path: Path, fill: Callable[[Path], Any], mode: int | None = None) -> Path:
    """``write_atomically`` for writers that take a file name, not a handle (rerun's
    ``FileSink``): ``fill(temporary path)`` writes the temporary file in ``path``'s folder, which
    is then fsynced and renamed over ``path``; if ``fill`` fails (or Ctrl-C stops it) the
    temporary file is removed, so nothing half-written ever has ``path``'s name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(descriptor)
    try:
        if mode is not None:
            os.chmod(temporary, mode)
        fill(Path(temporary))
        descriptor = os.open(temporary, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    _fsync_directory(path.parent)
    return path


def discard_temporaries(path: Path) -> None:
    """Remove what an atomic write of ``path`` that was killed (SIGKILL: no ``except`` ran) left
    in its folder: the temporary files, never ``path`` itself."""
    path = Path(path)
    for leftover in path.parent.glob(f".{glob.escape(path.name)}.????????"):  # mkstemp's 8 characters
        leftover.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> Path:
    """``text`` (UTF-8) into ``path``, atomically, readable as the umask allows."""
    return write_atomically(path, lambda handle: handle.write(text.encode("utf-8")), mode=shared_mode())


def shared_mode() -> int:
    """The permissions a new file gets under the process's umask (0644 under the usual 022)."""
    current = os.umask(0)
    os.umask(current)
    return 0o666 & ~current


def read_npz(path: Path, *, stored: bool = False, kinds: str = "biuf", cap: int = ARRAY_CAP,
             names: list[str] | None = None, shapes: dict[str, tuple[int, ...]] | None = None) -> dict:
    """The arrays of the ``.npz`` at ``path`` (``names``: only those), each member checked before it
    is read (``npy_member``). ``stored``: every member must be stored uncompressed, as our own
    writers store them, so that no member holds more than the file does. ``shapes``: members whose
    shape the caller knows. A truncated or foreign file is a ``RefusedFile``."""
    path = Path(path)
    room = path.stat().st_size
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            if len(infos) > MEMBERS_CAP:
                raise RefusedFile(f"holds {len(infos)} members, more than any of ours")
            arrays = {}
            for info in infos:
                name = info.filename.removesuffix(".npy")
                if names is not None and name not in names:
                    continue
                arrays[name] = npy_member(archive, info, room=room, stored=stored, kinds=kinds, cap=cap,
                                          shape=(shapes or {}).get(name))
            return arrays
    except zipfile.BadZipFile as error:
        raise RefusedFile(f"not a readable .npz (corrupt or truncated: {error})") from None
    except (EOFError, zipfile.LargeZipFile, NotImplementedError) as error:
        raise RefusedFile(f"not a readable .npz ({type(error).__name__}: {error})") from None


def npy_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, *, room: int, stored: bool = False,
               kinds: str = "biuf", cap: int = ARRAY_CAP, shape: tuple[int, ...] | None = None, dtype=None):
    """One ``.npy`` member of ``archive``, read only once it is known to hold what it declares: no
    larger than ``cap`` uncompressed and ``room`` compressed, stored if ``stored``, and with a
    header of a plain dtype (``kinds``) and of ``shape`` and ``dtype`` where they are given."""
    what = f"member {info.filename!r}"
    if info.file_size > cap:
        raise RefusedFile(f"{what} declares {info.file_size} bytes, more than {cap} (a hostile or damaged file)")
    if info.compress_size > room:
        raise RefusedFile(f"{what} claims more bytes than the file holds (corrupt or truncated)")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise RefusedFile(f"{what} is compressed with method {info.compress_type}, which sigmascope does not read")
    if stored and (info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size):
        raise RefusedFile(f"{what} is compressed; this kind of file stores its members uncompressed")
    with archive.open(info) as member:
        return read_npy(member, info.file_size, what=what, kinds=kinds, cap=cap, shape=shape, dtype=dtype)


def read_npy(handle: BinaryIO, size: int, *, what: str, kinds: str = "biuf", cap: int = ARRAY_CAP,
             shape: tuple[int, ...] | None = None, dtype=None):
    """The array in ``handle``, a ``.npy`` of ``size`` bytes: its header is read and checked (a
    dtype of ``kinds``, never an object or a structured one; ``shape``/``dtype`` where given; data
    that fills the ``size`` bytes exactly and is at most ``cap``) before any data is."""
    import numpy as np

    try:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            stored_shape, fortran, stored_dtype = np.lib.format.read_array_header_1_0(handle)
        elif version == (2, 0):
            stored_shape, fortran, stored_dtype = np.lib.format.read_array_header_2_0(handle)
        else:
            raise RefusedFile(f"{what} is a .npy of format {version}, which sigmascope does not read")
    except RefusedFile:
        raise
    except Exception as error:  # numpy parses the header as a Python literal: anything can go wrong there
        if isinstance(error, MemoryError):
            raise
        raise RefusedFile(f"{what} has no readable .npy header ({error})") from None
    if any(extent < 0 for extent in stored_shape):  # (-2, -1) holds 2 values by math.prod
        raise RefusedFile(f"{what} declares a negative extent, {list(stored_shape)}")
    if stored_dtype.hasobject or stored_dtype.fields is not None or stored_dtype.kind not in kinds:
        raise RefusedFile(f"{what} holds {stored_dtype}; only plain numbers are read")
    if (shape is not None and tuple(stored_shape) != tuple(shape)) or (dtype is not None and stored_dtype != dtype):
        wanted = f"{np.dtype(dtype) if dtype is not None else 'numbers'} of shape {list(shape or stored_shape)}"
        raise RefusedFile(f"{what} holds {stored_dtype}{list(stored_shape)}, not the {wanted} expected")
    nbytes = math.prod(stored_shape) * stored_dtype.itemsize  # Python ints: no overflow
    left = size - handle.tell()
    if nbytes > cap or nbytes != left:
        raise RefusedFile(f"{what} declares {stored_dtype}{list(stored_shape)} ({nbytes} bytes) in {left} bytes "
                          "of data (corrupt, truncated or hostile)")
    data = handle.read(nbytes)
    if len(data) != nbytes:
        raise RefusedFile(f"{what} is truncated ({len(data)} of {nbytes} bytes)")
    return np.frombuffer(data, dtype=stored_dtype).reshape(stored_shape, order="F" if fortran else "C").copy()


def check_json_size(data: bytes, *, what: str, cap: int = JSON_CAP) -> None:
    """``RefusedFile`` unless ``parse_json`` would parse ``data`` (a writer checks what it writes
    with it, so that it never writes a file its reader refuses)."""
    if len(data) > cap:
        raise RefusedFile(f"{what} is {len(data)} bytes, more than the {cap} any of ours needs")
    containers = data.count(b"[") + data.count(b"{") + data.count(b'"') // 2
    if containers > JSON_CONTAINERS:
        raise RefusedFile(f"{what} holds over {JSON_CONTAINERS} objects, lists and strings: not one of ours")
    if data.count(b",") >= JSON_VALUES:
        raise RefusedFile(f"{what} holds over {JSON_VALUES} values: not one of ours")


def parse_json(text: bytes | str, *, what: str, cap: int = JSON_CAP) -> Any:
    """The JSON value of ``text``, refused (``RefusedFile``) before parsing when it is larger than
    ``cap`` bytes, would make more than ``JSON_CONTAINERS`` objects, lists and strings (a few
    bytes of text each, tens of bytes of memory) or more than ``JSON_VALUES`` values, and after
    parsing when it nests deeper than ``JSON_DEPTH`` (whatever reads it next may recurse). The
    memory it takes is then at most a few hundred MB, whatever the text."""
    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    check_json_size(data, what=what, cap=cap)
    try:
        value = json.loads(data)
    except RecursionError:
        raise RefusedFile(f"{what} nests deeper than {JSON_DEPTH} levels") from None
    except ValueError as error:  # JSONDecodeError and UnicodeDecodeError
        raise RefusedFile(f"{what} is not JSON ({error})") from None
    stack = [(value, 1)]
    while stack:  # iterative: the check itself must not recurse
        item, depth = stack.pop()
        if depth > JSON_DEPTH:
            raise RefusedFile(f"{what} nests deeper than {JSON_DEPTH} levels")
        if isinstance(item, dict):
            stack.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            stack.extend((v, depth + 1) for v in item if isinstance(v, (dict, list)))
    return value


def canonical_json(value: Any) -> str:
    """One JSON text per value (keys sorted, anything unknown as its str): for comparing configs."""
    return json.dumps(value, sort_keys=True, default=str)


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
