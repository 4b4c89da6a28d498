"""The serial link to a rig (pyserial): a reader thread that decodes the incoming stream, counts
what it rejects and the device's sequence gaps, and journals every byte either way; sending,
waiting for a reply, and requests that are retried when their answer is lost.

A read error, or a silence longer than ``link_timeout`` while several messages in a row went
unanswered, marks the link lost: the next send or wait raises ``LinkLost``, naming the journal.

With ``realtime=True`` the reader thread runs, and the control loop runs during episodes, under
Linux's SCHED_FIFO real-time policy (``realtime_priority``): a busy core then cannot keep them
waiting for the CPU past a control period. It needs root, CAP_SYS_NICE or an ``rtprio`` limit
(``ulimit -r``); without one, ``open()`` says so.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from sigmascope.hardware import protocol as p
from sigmascope.hardware.errors import LinkLost, Refused, RigError
from sigmascope.hardware.journal import Journal
from sigmascope.util.extras import require

SWITCH_INTERVAL = 2e-4  # s
# s for a frame to leave: a frame takes well under 1 ms on the line, so this only catches a stuck
# one. pyserial also raises when its thread got the CPU back late, after the bytes went out; 0.5 s
# did that on a loaded 2-core machine (the device's watchdog stops the motor meanwhile anyway).
WRITE_TIMEOUT = 2.0
REALTIME_PRIORITY = 50  # SCHED_FIFO priority (1-99) of the driver's threads with realtime=True
DEVICE_PRIORITY = 60  # an emulator's with --realtime: above the driver's, as the rig's own CPU would be


@contextlib.contextmanager
def realtime_priority(enabled: bool = True, priority: int = REALTIME_PRIORITY):
    """The calling thread under SCHED_FIFO at ``priority`` for the block, then as it was (Linux
    applies a policy per thread; threads started inside the block inherit it). ``RigError``
    when the system refuses it."""
    if not enabled:
        yield
        return
    try:
        policy, parameters = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as error:  # AttributeError: no such call on this system
        raise RigError(f"real-time scheduling (SCHED_FIFO) was refused ({error}): it needs root, CAP_SYS_NICE or "
                       "an rtprio limit (ulimit -r, or 'rtprio' in /etc/security/limits.conf); or run without "
                       "--realtime") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, parameters)


def answers(message: p.Message, seq: int) -> bool:
    """Whether ``message`` is the device's answer to the host's message ``seq``."""
    return (message.kind == "STATE" and message["ack_seq"] == seq) or (
        message.kind == "NACK" and message["rejected_seq"] == seq)


class Link:
    """The port, its reader thread and the session's journal; ``open()`` before sending."""

    def __init__(self, port: str, journal: Path, link_timeout: float = 0.5, baudrate: int = 1_000_000,
                 realtime: bool = False):
        self.port, self.baudrate = port, baudrate
        self.realtime = realtime
        self.link_timeout = link_timeout
        self.journal = Journal(Path(journal))
        self.decoder = p.Decoder()
        self.seq = 0
        self.last_state: p.Message | None = None
        self.device_seq: int | None = None
        self.sequence_gaps = 0
        self._serial = None
        self._replies: queue.Queue = queue.Queue()
        self._reader: threading.Thread | None = None
        self._lost: str | None = None
        self._last_byte = 0.0
        self._closing = threading.Event()
        self._awaiting = False  # silence only counts as a lost link while an answer is due
        self._unanswered = 0  # messages sent since the last byte received

    @property
    def lost(self) -> str | None:
        """Why the link was lost, or None while it is up."""
        return self._lost

    def open(self) -> None:
        require("hardware")
        import serial

        # The reader thread must get the interpreter within a fraction of a 2 ms control period;
        # Python's default switch interval (5 ms) would make it wait. Process-wide, on purpose.
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))

        try:
            self._serial = serial.Serial(self.port, self.baudrate, timeout=0.05, write_timeout=WRITE_TIMEOUT)
        except (serial.SerialException, OSError) as error:
            raise RigError(f"cannot open {self.port}: {error}") from None
        self._lost, self._last_byte = None, time.monotonic()
        self._closing.clear()
        reader = threading.Thread(target=self._read_loop, name="rig-reader", daemon=True)
        try:
            with realtime_priority(self.realtime):  # the reader inherits the policy; this thread gets its own back
                reader.start()
        except RigError:
            self.close()
            raise
        self._reader = reader

    def close(self) -> None:
        self._closing.set()
        if self._reader is not None:
            self._reader.join(timeout=1)
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
        self._serial = None

    def _read_loop(self) -> None:
        import serial

        while not self._closing.is_set():
            try:
                # One byte or the timeout, then whatever else has arrived: read(n) alone would wait
                # for n bytes and hand a whole batch of replies over late.
                data = self._serial.read(1)
                if data:
                    data += self._serial.read(self._serial.in_waiting)
            except (serial.SerialException, OSError, TypeError, AttributeError) as error:
                self._lost = f"the serial link failed ({error})"
                self.journal.note(event="link lost", reason=self._lost)
                return
            if not data:
                continue
            self._last_byte = time.monotonic()
            self._unanswered = 0
            self.journal.raw(Journal.RECEIVED, data)
            for message in self.decoder.feed(data):
                self._track_sequence(message)
                self._replies.put(message)

    def _track_sequence(self, message: p.Message) -> None:
        if self.device_seq is not None:
            gap = (message.seq - self.device_seq - 1) & 0xFFFF
            if 0 < gap < 0x8000:
                self.sequence_gaps += gap
                self.journal.note(event="sequence gap", missing=gap, after=self.device_seq)
        self.device_seq = message.seq

    def _check_link(self) -> None:
        # Silence means a lost link only when several messages in a row went unanswered: one
        # corrupted reply is a missing answer, not a dead line.
        silent = time.monotonic() - self._last_byte > self.link_timeout and self._unanswered >= 3
        if self._lost is None and silent and self._awaiting:
            self._lost = f"no byte from the rig for {self.link_timeout:.2f} s"
            self.journal.note(event="link lost", reason=self._lost)
        if self._lost is not None:
            raise LinkLost(f"{self.port}: {self._lost}; the journal is in {self.journal.folder}")

    def send(self, kind: str, **fields) -> int:
        """Send one message; its seq."""
        self._check_link()
        self.seq = (self.seq + 1) & 0xFFFF
        frame = p.encode(kind, self.seq, int(time.monotonic() * 1e6), **fields)
        self.journal.raw(Journal.SENT, frame)
        self._unanswered += 1
        try:
            self._serial.write(frame)
        except Exception as error:  # noqa: BLE001 (a vanished port raises several kinds)
            self._lost = f"writing failed ({error})"
            raise LinkLost(f"{self.port}: {self._lost}; the journal is in {self.journal.folder}") from None
        return self.seq

    def wait_for(self, accept: Callable[[p.Message], bool], deadline: float) -> p.Message | None:
        """The first reply ``accept`` takes before ``deadline`` (monotonic s); None if none."""
        self._awaiting = True
        try:
            while True:
                self._check_link()
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                try:
                    message = self._replies.get(timeout=min(left, 0.05))
                except queue.Empty:
                    continue
                if message.kind == "STATE":
                    self.last_state = message
                if accept(message):
                    return message
        finally:
            self._awaiting = False

    def request(self, kind: str, timeout: float = 0.25, attempts: int = 3, **fields) -> p.Message:
        """Send and wait for the device's answer: INFO, PONG, or the STATE or NACK of this seq.
        These messages are idempotent, so an answer lost on the line is asked for again, up to
        ``attempts`` times."""
        replies = {"HELLO": "INFO", "PING": "PONG"}  # answered by kind; the rest by seq
        for _ in range(attempts):
            seq = self.send(kind, **fields)

            def answer(message: p.Message, seq=seq) -> bool:
                return message.kind == replies[kind] if kind in replies else answers(message, seq)

            reply = self.wait_for(answer, time.monotonic() + timeout)
            if reply is None:
                self.journal.note(event="no answer", kind=kind, seq=seq)
                continue
            if reply.kind == "NACK":
                raise Refused(kind, reply["reason"])
            return reply
        raise RigError(f"{self.port}: no answer to {kind} in {attempts} attempts of {timeout:.2f} s")
