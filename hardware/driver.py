"""The host's driver of a pendulum rig on a serial port (pyserial): a fixed-rate control loop on
absolute deadlines, an append-only journal of every byte and every sample, and the safety rules
of docs/hardware-protocol.md on the host's side.

- **Link.** A reader thread decodes the incoming stream (``protocol.Decoder``) and counts what
  it rejects. Every byte either way goes to the journal with the host time. A read error or a
  silence longer than ``link_timeout`` marks the link lost.
- **Control step.** The driver sends CMD and waits, until the step's deadline, for the STATE
  whose ack_seq is that CMD. A sample that does not arrive is counted as missing, and the
  episode is flagged invalid; it is never silently dropped. Gaps in the device's sequence
  numbers (frames lost on the line) are counted too.
- **Safety.**
  - Commands are clamped to the smaller of the host's and the device's current limit.
  - A NaN or infinite command becomes zero and aborts the episode.
  - ``session()`` disarms on exit, on an exception, and on SIGINT and SIGTERM.
- **Reconnection.** ``reconnect()`` retries with exponential backoff and compares the boot id.
  A new one means the device rebooted and its zero is lost: ``zeroed`` is then false, and
  positions mean nothing until ``zero()``.
- **Reset.** ``reset()`` damps the swing until the arm is at rest for a set time, or fails
  after a timeout.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from sigmascope.extras import require
from sigmascope.hardware import protocol as p

SWITCH_INTERVAL = 2e-4  # s


class RigError(RuntimeError):
    """Something a user must act on: no device, a lost link, a refused command, a reboot."""


class LinkLost(RigError):
    pass


class Refused(RigError):
    """The device answered NACK; ``reason`` is its code (protocol.NACK_REASONS)."""

    def __init__(self, kind: str, reason: int):
        self.kind, self.reason = kind, reason
        super().__init__(f"the rig refused {kind}: {p.NACK_REASONS.get(reason, str(reason))}")


LATCHED_REASON = 6  # NACK: the watchdog (or a fault) latched


class RigRebooted(RigError):
    pass


@dataclass
class Info:
    protocol: int
    firmware: int
    boot_id: int
    counts_per_rev: int
    current_limit_ma: int
    tick_rate_hz: int
    watchdog_ms: int


@dataclass
class Episode:
    """What one episode measured, step by step, and whether it can be trusted."""

    rate_hz: float
    position: list[int] = field(default_factory=list)  # counts, at each step's STATE
    velocity: list[int] = field(default_factory=list)  # counts / s
    command_ma: list[int] = field(default_factory=list)
    applied_ma: list[int] = field(default_factory=list)
    host_time: list[float] = field(default_factory=list)  # s since the episode began
    missing: int = 0  # steps whose STATE never came
    missed_deadlines: int = 0  # steps that began late
    sequence_gaps: int = 0  # device frames lost on the line
    rejected_frames: int = 0  # corrupt frames received during the episode
    aborted: str | None = None  # why the episode stopped early
    latency_s: list[float] = field(default_factory=list)  # CMD sent to its STATE received

    @property
    def valid(self) -> bool:
        return self.missing == 0 and self.sequence_gaps == 0 and self.aborted is None

    def angles(self, counts_per_rev: int) -> np.ndarray:
        return np.asarray(self.position, dtype=float) * 2 * np.pi / counts_per_rev

    def velocities(self, counts_per_rev: int) -> np.ndarray:
        return np.asarray(self.velocity, dtype=float) * 2 * np.pi / counts_per_rev


class Journal:
    """Append-only files of one session: ``bytes.log`` holds records of (direction u8, host time
    f64, length u32, bytes); ``samples.jsonl`` holds one JSON line per sample and event. Both are
    flushed as they are written, so a crash loses at most what the OS had not been handed."""

    RECORD = struct.Struct("<BdI")
    RECEIVED, SENT = 0, 1

    def __init__(self, folder: Path):
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self._bytes = open(folder / "bytes.log", "ab", buffering=0)
        self._samples = open(folder / "samples.jsonl", "a", buffering=1)
        self._lock = threading.Lock()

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


def _answers(message: p.Message, seq: int) -> bool:
    """Whether ``message`` is the device's answer to the host's message ``seq``."""
    return (message.kind == "STATE" and message["ack_seq"] == seq) or (
        message.kind == "NACK" and message["rejected_seq"] == seq)


class Rig:
    """One rig on ``port``. ``connect()`` says HELLO and configures it; use it inside
    ``session()`` so that it is disarmed whatever happens."""

    def __init__(self, port: str, journal: Path, current_limit_ma: int = 1000, watchdog_ms: int = 50,
                 slew_ma_per_ms: int = 0, link_timeout: float = 0.5, baudrate: int = 1_000_000):
        self.port, self.baudrate = port, baudrate
        self.host_limit_ma, self.watchdog_ms, self.slew_ma_per_ms = current_limit_ma, watchdog_ms, slew_ma_per_ms
        self.link_timeout = link_timeout
        self.journal = Journal(Path(journal))
        self.decoder = p.Decoder()
        self.info: Info | None = None
        self.limit_ma = current_limit_ma
        self.zeroed = False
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

    # -- the link --------------------------------------------------------------------------------

    def open(self) -> None:
        require("hardware")
        import serial

        # The reader thread must get the interpreter within a fraction of a 2 ms control period;
        # Python's default switch interval (5 ms) would make it wait. Process-wide, on purpose.
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL))

        try:
            self._serial = serial.Serial(self.port, self.baudrate, timeout=0.05, write_timeout=0.5)
        except (serial.SerialException, OSError) as error:
            raise RigError(f"cannot open {self.port}: {error}") from None
        self._lost, self._last_byte = None, time.monotonic()
        self._closing.clear()
        self._reader = threading.Thread(target=self._read_loop, name="rig-reader", daemon=True)
        self._reader.start()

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
        except Exception as error:  # a vanished port raises several kinds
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
        answers = {"HELLO": "INFO", "PING": "PONG"}
        for _ in range(attempts):
            seq = self.send(kind, **fields)

            def answer(message: p.Message, seq=seq) -> bool:
                return message.kind == answers[kind] if kind in answers else _answers(message, seq)

            reply = self.wait_for(answer, time.monotonic() + timeout)
            if reply is None:
                self.journal.note(event="no answer", kind=kind, seq=seq)
                continue
            if reply.kind == "NACK":
                raise Refused(kind, reply["reason"])
            return reply
        raise RigError(f"{self.port}: no answer to {kind} in {attempts} attempts of {timeout:.2f} s")

    # -- the device --------------------------------------------------------------------------

    def connect(self) -> Info:
        """HELLO, then CONFIG with the smaller of the host's and the device's current limit."""
        if self._serial is None:
            self.open()
        reply = self.request("HELLO", protocol=p.PROTOCOL_VERSION)
        info = Info(reply["protocol"], reply["firmware"], reply["boot_id"], reply["counts_per_rev"],
                    reply["current_limit_ma"], reply["tick_rate_hz"], reply["watchdog_ms"])
        if info.protocol != p.PROTOCOL_VERSION:
            raise RigError(f"the rig speaks protocol {info.protocol}, this host {p.PROTOCOL_VERSION}")
        if self.info is not None and info.boot_id != self.info.boot_id:
            self.zeroed = False
            self.info = info
            self.journal.note(event="reboot", boot_id=info.boot_id)
            raise RigRebooted(f"the rig rebooted (boot id {info.boot_id:08x}): its encoder zero is lost; "
                              "zero it again before training")
        self.info = info
        self.limit_ma = min(self.host_limit_ma, info.current_limit_ma)
        self.request("CONFIG", watchdog_ms=self.watchdog_ms, current_limit_ma=self.limit_ma,
                     slew_ma_per_ms=self.slew_ma_per_ms, stream_rate_hz=0)
        self.journal.note(event="connected", **info.__dict__, limit_ma=self.limit_ma)
        return info

    def reconnect(self, attempts: int = 5, first_wait: float = 0.1) -> Info:
        """Reopen the port and say HELLO again, waiting 0.1, 0.2, 0.4 ... s between attempts."""
        wait, last = first_wait, None
        for _ in range(attempts):
            self.close()
            try:
                self.open()
                return self.connect()
            except RigRebooted:
                raise
            except RigError as error:
                last = error
                time.sleep(wait)
                wait *= 2
        raise RigError(f"{self.port}: no rig after {attempts} attempts ({last})")

    def zero(self) -> None:
        self.request("ZERO")
        self.zeroed = True

    def arm(self) -> None:
        self.request("ARM")

    def disarm(self) -> None:
        self.request("DISARM")

    def clear(self) -> None:
        self.request("CLEAR")

    @contextlib.contextmanager
    def session(self):
        """Connected, and disarmed on the way out, however it is left (SIGTERM included)."""
        previous = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None

        def terminate(*_):
            raise KeyboardInterrupt

        if previous is not None:
            signal.signal(signal.SIGTERM, terminate)
        try:
            if self.info is None:
                self.connect()
            yield self
        finally:
            with contextlib.suppress(RigError, OSError):
                self.disarm()
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            self.close()
            self.journal.close()

    # -- episodes --------------------------------------------------------------------------

    def command(self, current_ma: float) -> tuple[int, str | None]:
        """A finite command clamped to the limit, in integer mA; NaN or inf gives (0, reason)."""
        if not math.isfinite(current_ma):
            return 0, f"non-finite command {current_ma!r}"
        return int(round(max(-self.limit_ma, min(self.limit_ma, current_ma)))), None

    def episode(self, controller: Callable[[p.Message], float], steps: int, rate_hz: float) -> Episode:
        """``steps`` control steps at ``rate_hz`` on absolute deadlines. Each step sends
        ``controller(last STATE)`` (mA) and waits, until the next deadline, for its STATE."""
        period = 1.0 / rate_hz
        result = Episode(rate_hz)
        gaps0, rejected0 = self.sequence_gaps, self.decoder.rejected_total
        self.arm()
        began = time.monotonic()
        try:
            for step in range(steps):
                deadline = began + step * period
                late = time.monotonic() - deadline
                if late > 0.5 * period:
                    result.missed_deadlines += 1
                else:
                    time.sleep(max(0.0, -late))
                wanted, problem = self.command(float(controller(self.last_state)))
                if problem is not None:
                    self.send("CMD", current_ma=0)
                    result.aborted = problem
                    break
                sent_at = time.monotonic()
                seq = self.send("CMD", current_ma=wanted)
                state = self.wait_for(lambda m, seq=seq: _answers(m, seq), began + (step + 1) * period)
                if state is not None and state.kind == "NACK":  # disarmed under us: a watchdog, a reboot
                    result.aborted = f"the rig refused CMD: {p.NACK_REASONS.get(state['reason'], state['reason'])}"
                    self.journal.note(event="refused", step=step, seq=seq, reason=result.aborted)
                    break
                if state is None:
                    result.missing += 1
                    self.journal.note(event="missing sample", step=step, seq=seq)
                    continue
                result.latency_s.append(time.monotonic() - sent_at)
                result.position.append(state["position"])
                result.velocity.append(state["velocity"])
                result.command_ma.append(wanted)
                result.applied_ma.append(state["applied_ma"])
                result.host_time.append(sent_at - began)
                self.journal.note(step=step, seq=seq, command_ma=wanted, position=state["position"],
                                  velocity=state["velocity"], applied_ma=state["applied_ma"], status=state["status"])
        except LinkLost as error:
            result.aborted = str(error)
            raise
        finally:
            if self._lost is None:  # first: an fsync can outlast the watchdog while still armed
                with contextlib.suppress(RigError):
                    self.disarm()
            result.sequence_gaps = self.sequence_gaps - gaps0
            result.rejected_frames = self.decoder.rejected_total - rejected0
            self.journal.note(event="episode", steps=steps, rate_hz=rate_hz, missing=result.missing,
                              sequence_gaps=result.sequence_gaps, rejected_frames=result.rejected_frames,
                              missed_deadlines=result.missed_deadlines, aborted=result.aborted, valid=result.valid)
            self.journal.sync()
        return result

    def reset(self, gain_ma_per_rad_s: float = 300.0, rest_speed: float = 0.05, rest_time: float = 0.5,
              timeout: float = 20.0, rate_hz: float = 100.0) -> float:
        """Damp the swing (current = -gain x velocity) until the speed stays under ``rest_speed``
        rad/s for ``rest_time`` s; the seconds it took. ``RigError`` after ``timeout`` s."""
        if self.info is None:
            raise RigError("connect first")
        scale = 2 * np.pi / self.info.counts_per_rev
        self.arm()
        began = time.monotonic()
        resting_since = None
        try:
            step = 0
            while True:
                now = time.monotonic()
                if now - began > timeout:
                    raise RigError(f"the arm did not come to rest within {timeout:.0f} s")
                speed = abs(self.last_state["velocity"] * scale) if self.last_state is not None else 0.0
                if speed < rest_speed:
                    resting_since = resting_since if resting_since is not None else now
                    if now - resting_since >= rest_time:
                        return now - began
                else:
                    resting_since = None
                velocity = self.last_state["velocity"] * scale if self.last_state is not None else 0.0
                seq = self.send("CMD", current_ma=self.command(-gain_ma_per_rad_s * velocity)[0])
                reply = self.wait_for(lambda m, seq=seq: _answers(m, seq), began + (step + 1) / rate_hz)
                if reply is not None and reply.kind == "NACK":
                    raise Refused("the reset's CMD", reply["reason"])
                step += 1
                time.sleep(max(0.0, began + step / rate_hz - time.monotonic()))
        finally:
            with contextlib.suppress(RigError):
                self.disarm()
