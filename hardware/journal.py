"""The append-only journal of one rig session: every byte either way and every sample, with the
host time, so that what happened on the line can be reconstructed after the fact (a crash, a
pulled cable) and a suspicious episode checked byte by byte."""

from __future__ import annotations

import contextlib
import json
import os
import struct
import threading
import time
from pathlib import Path


class Journal:
    """Append-only files of one session: ``bytes.log`` holds records of (direction u8, host time
    f64, length u32, bytes); ``samples.jsonl`` holds one JSON line per sample and event. Both are
    flushed as they are written, so a crash loses at most what the OS had not been handed."""

    RECORD = struct.Struct("<BdI")
    RECEIVED, SENT = 0, 1

    def __init__(self, folder: Path):
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        # Open for the whole session, closed by close(): not a with block.
        self._bytes = open(folder / "bytes.log", "ab", buffering=0)  # noqa: SIM115
        self._samples = open(folder / "samples.jsonl", "a", buffering=1)  # noqa: SIM115
        self._lock = threading.Lock()  # the reader thread and the control loop both write

    def raw(self, direction: int, data: bytes) -> None:
        with self._lock:
            self._bytes.write(self.RECORD.pack(direction, time.time(), len(data)) + data)

    def note(self, **record) -> None:
        with self._lock:
            self._samples.write(json.dumps({"time": time.time(), **record}) + "\n")

    def sync(self) -> None:
        with self._lock:
            self._samples.flush()
            os.fsync(self._bytes.fileno())
            os.fsync(self._samples.fileno())

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self.sync()
        self._bytes.close()
        self._samples.close()

    @classmethod
    def read_bytes(cls, path: Path) -> list[tuple[int, float, bytes]]:
        data, out, at = Path(path).read_bytes(), [], 0
        while at + cls.RECORD.size <= len(data):
            direction, stamp, length = cls.RECORD.unpack_from(data, at)
            at += cls.RECORD.size
            out.append((direction, stamp, data[at:at + length]))
            at += length
        return out
