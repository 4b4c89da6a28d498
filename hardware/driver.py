"""The host's driver of a pendulum rig on a serial port (pyserial): a fixed-rate control loop on
absolute deadlines, an append-only journal of every byte and every sample, and the safety rules
of docs/hardware-protocol.md on the host's side. ``Rig`` is the one object a user holds; the
parts live beside it, and their public names are re-exported here:

- **Link** (``hardware.link``). A reader thread decodes the incoming stream
  (``protocol.Decoder``) and counts what it rejects. Every byte either way goes to the journal
  (``hardware.journal``) with the host time. A read error or a silence longer than
  ``link_timeout`` marks the link lost.
- **Control step** (``hardware.control``). The driver sends CMD and waits, until the step's
  deadline, for the STATE whose ack_seq is that CMD. A sample that does not arrive is counted as
  missing, and the episode is flagged invalid; it is never silently dropped. Gaps in the
  device's sequence numbers (frames lost on the line) are counted too.
- **Safety.**
  - Commands are clamped to the smaller of the host's and the device's current limit.
  - A NaN or infinite command becomes zero and aborts the episode.
  - ``session()`` disarms on exit, on an exception, and on SIGINT and SIGTERM.
- **Reconnection.** ``reconnect()`` retries with exponential backoff and compares the boot id.
  A new one means the device rebooted and its zero is lost: ``zeroed`` is then false, and
  positions mean nothing until ``zero()``.
- **Real time.** ``realtime=True`` runs the reader thread, and the control loop during
  episodes, under SCHED_FIFO (``hardware.link.realtime_priority``), as control loops on a
  bench are run, so that other work on the computer cannot delay a step past its deadline.
- **Reset.** ``reset()`` damps the swing until the arm is at rest for a set time, or fails
  after a timeout.
- **Errors** (``hardware.errors``): every one a user must act on is a ``RigError``.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sigmascope.hardware import protocol as p
from sigmascope.hardware.control import Episode, damp_to_rest, run_episode
from sigmascope.hardware.errors import LATCHED_REASON, LinkLost, Refused, RigError, RigRebooted
from sigmascope.hardware.journal import Journal
from sigmascope.hardware.link import SWITCH_INTERVAL, Link

__all__ = ["LATCHED_REASON", "SWITCH_INTERVAL", "Episode", "Info", "Journal", "LinkLost", "Refused", "Rig",
           "RigError", "RigRebooted"]


@dataclass
class Info:
    protocol: int
    firmware: int
    boot_id: int
    counts_per_rev: int
    current_limit_ma: int
    tick_rate_hz: int
    watchdog_ms: int


class Rig(Link):
    """One rig on ``port``. ``connect()`` says HELLO and configures it; use it inside
    ``session()`` so that it is disarmed whatever happens."""

    def __init__(self, port: str, journal: Path, current_limit_ma: int = 1000, watchdog_ms: int = 50,
                 slew_ma_per_ms: int = 0, link_timeout: float = 0.5, baudrate: int = 1_000_000, speed: float = 1.0,
                 realtime: bool = False):
        super().__init__(port, journal, link_timeout=link_timeout, baudrate=baudrate, realtime=realtime)
        if not speed >= 1.0:
            raise RigError(f"speed must be at least 1 (real time), got {speed!r}")
        self.host_limit_ma, self.watchdog_ms, self.slew_ma_per_ms = current_limit_ma, watchdog_ms, slew_ma_per_ms
        # 1: real time, a real rig's. Above 1 only against an emulator in lock-step (its device time
        # moves one control period per CMD): the steps' deadlines come ``speed`` times closer
        # (math.inf: each step as soon as the last one's STATE is in).
        self.speed = float(speed)
        self.info: Info | None = None
        self.limit_ma = current_limit_ma
        self.zeroed = False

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
        # Signal handlers can only be installed from the main thread; elsewhere SIGTERM keeps its own.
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
        """``steps`` control steps at ``rate_hz`` on absolute deadlines (``speed`` times closer
        than real time). Each step sends ``controller(last STATE)`` (mA) and waits, until the
        next deadline, for its STATE (faster than real time: at least ``control.REPLY_TIMEOUT``)."""
        return run_episode(self, controller, steps, rate_hz)

    def reset(self, gain_ma_per_rad_s: float = 300.0, rest_speed: float = 0.05, rest_time: float = 0.5,
              timeout: float = 20.0, rate_hz: float = 100.0) -> float:
        """Damp the swing (current = -gain x velocity) until the speed stays under ``rest_speed``
        rad/s for ``rest_time`` s; the seconds it took. ``RigError`` after ``timeout`` s."""
        return damp_to_rest(self, gain_ma_per_rad_s, rest_speed, rest_time, timeout, rate_hz)
