"""An emulated rig on a pseudo-terminal: the firmware's side of the protocol (``hardware.device``)
over a physics model of the pendulum, with what a real rig has.

The physics is the MuJoCo pendulum's rig model (``landscapes.mujoco.pendulum.RigParameters``:
J phi'' = k i - m g l sin phi - b phi' - c sign phi', phi = 0 hanging, in SI units) integrated
by RK4 at the tick rate (1 kHz), and around it:

- a 14-bit encoder: positions quantized to 16384 counts per revolution, velocity as counts per
  second over the last ``velocity_window`` ticks;
- current-sensor noise (``current_noise_ma``), and a delay of ``delay_ticks`` between the
  current the firmware drives and the torque;
- the firmware's current limit, slew and watchdog (50 ms by default, latched).

The clock is the wall clock by default: ticks are run as real time passes, so a host driving it
at 500 Hz must keep up. With ``lockstep_ticks`` it is a virtual clock instead: the device time
moves only when something moves it (and the tick at the instant it is moved to runs then, as
the firmware's main loop runs it), by ``lockstep_ticks`` ticks after each CMD is answered (the
host's control period: the lock-step mode, in which an episode runs as fast as the host's round
trips allow and exactly as it would in real time), and by ``advance(seconds)``, which a test
calls to let device time pass, so that what it asserts about device time is exact whatever the
machine's load. Faults, each from a seed so a test is repeatable (in device time, which on the
virtual clock passes only as it is moved):

- ``corrupt_rate``: each byte of a sent frame's body is altered with this probability (the
  delimiter never is);
- ``drop_rate``: a sent frame is lost;
- ``stall_at`` and ``stall_for``: the firmware stops reading (seconds of device time);
- ``unplug_at``: the line goes dead (the pseudo-terminal is closed);
- ``reboot_at``: a new boot id, disarmed, the zero lost.

``events`` records what happened, with the device time.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from sigmascope.hardware import protocol as p
from sigmascope.hardware.device import Device, Sensors
from sigmascope.landscapes.mujoco.pendulum import RigParameters


@dataclass(frozen=True)
class EmulatorOptions:
    rig: RigParameters = field(default_factory=RigParameters)
    counts_per_rev: int = 16384
    board_limit_ma: int = 1000
    tick_rate_hz: int = 1000
    current_noise_ma: float = 5.0
    delay_ticks: int = 1
    velocity_window: int = 10
    coulomb_smoothing: float = 1e-2  # rad/s: tanh(phi' / this) for Coulomb friction's sign
    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    stall_at: float | None = None
    stall_for: float = 0.0
    unplug_at: float | None = None
    reboot_at: float | None = None
    seed: int = 0
    lockstep_ticks: int | None = None  # None: the wall clock; else the virtual clock, moved this much per CMD


def lockstep_ticks(rate_hz: float, tick_rate_hz: int = 1000) -> int:
    """The ``lockstep_ticks`` of a host controlling at ``rate_hz``: the ticks in one control
    period; ``ValueError`` when the period is not a whole number of ticks."""
    ticks = tick_rate_hz / rate_hz if rate_hz > 0 else 0.0
    if ticks < 1 or ticks != int(ticks):
        raise ValueError(f"a control rate of {rate_hz:g} Hz is not a whole number of the rig's {tick_rate_hz} Hz ticks")
    return int(ticks)


def raw_pty() -> tuple[int, int, str]:
    """A new pseudo-terminal in raw mode (no echo, no line discipline: bytes pass as they are):
    its master (non-blocking) and slave descriptors, and the slave's path, the port a host opens."""
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


def close(*descriptors) -> None:
    """Close each descriptor that is open (None and closed ones are skipped)."""
    for fd in descriptors:
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass


def damaged(frame: bytes, options: EmulatorOptions, rng, events: list, now_us: int) -> bytes | None:
    """What of a frame the device sends reaches the host: None when the line loses it
    (``drop_rate``), else the frame with bytes of its body altered (``corrupt_rate``; never into
    a zero, and the delimiter is left alone, so each corrupted frame is one frame the host must
    reject). The loss or damage goes into ``events`` at ``now_us``."""
    if options.drop_rate and rng.random() < options.drop_rate:
        events.append(("dropped frame", now_us))
        return None
    data = bytearray(frame)
    if options.corrupt_rate:
        hits = np.nonzero(rng.random(len(data) - 1) < options.corrupt_rate)[0]
        for i in hits:
            data[i] = (data[i] ^ int(rng.integers(1, 256))) or 1
        if len(hits):
            events.append(("corrupted frame", now_us))
    return bytes(data)


def stalled(options: EmulatorOptions, now_us: int) -> bool:
    """Whether the firmware is not reading at ``now_us`` (``stall_at``, ``stall_for``)."""
    begins = options.stall_at
    return begins is not None and begins * 1e6 <= now_us < (begins + options.stall_for) * 1e6


class Pendulum:
    """The arm's state (phi rad, phi' rad/s) and an RK4 step of dt seconds at a current in A."""

    def __init__(self, rig: RigParameters, smoothing: float):
        self.rig, self.smoothing = rig, smoothing
        self.phi = self.omega = 0.0

    def _acceleration(self, phi: float, omega: float, current: float) -> float:
        r = self.rig
        friction = r.viscous_friction * omega + r.coulomb_friction * math.tanh(omega / self.smoothing)
        return (r.torque_constant * current - r.mgl * math.sin(phi) - friction) / r.inertia

    def step(self, current: float, dt: float) -> None:
        phi, omega = self.phi, self.omega
        k1p, k1v = omega, self._acceleration(phi, omega, current)
        k2p, k2v = omega + dt / 2 * k1v, self._acceleration(phi + dt / 2 * k1p, omega + dt / 2 * k1v, current)
        k3p, k3v = omega + dt / 2 * k2v, self._acceleration(phi + dt / 2 * k2p, omega + dt / 2 * k2v, current)
        k4p, k4v = omega + dt * k3v, self._acceleration(phi + dt * k3p, omega + dt * k3v, current)
        self.phi = phi + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        self.omega = omega + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


class Emulator:
    """``start()`` opens the pseudo-terminal and runs the rig in a thread; ``path`` is the port."""

    def __init__(self, options: EmulatorOptions = EmulatorOptions()):
        self.options = options
        self.rng = np.random.default_rng(options.seed)
        self.pendulum = Pendulum(options.rig, options.coulomb_smoothing)
        self.device = self._boot()
        self.receiver = p.Decoder()
        self.events: list[tuple[str, int]] = []  # (what, device time in us)
        self.path: str | None = None
        self._counts_history = [0] * (options.velocity_window + 1)
        self._delay = [0] * max(1, options.delay_ticks + 1)
        self._master = self._slave = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._began = 0.0
        self._tick = 0
        self._target = 0  # the virtual clock: the tick the device runs up to
        self._moved = threading.Condition()
        self.unplugged = False
        self.last_received_us: int | None = None
        self.zero_current_us: int | None = None  # when the driven current last became zero

    def _boot(self) -> Device:
        boot_id = int(self.rng.integers(1, 2**32))
        return Device(boot_id, self.options.counts_per_rev, self.options.board_limit_ma, self.options.tick_rate_hz)

    # -- the pseudo-terminal -------------------------------------------------------------------

    def start(self) -> str:
        self._master, self._slave, self.path = raw_pty()
        self._began = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="rig-emulator", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        self._stop.set()
        with self._moved:
            self._moved.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2)
        close(self._master, self._slave)
        self._master = self._slave = None

    def __enter__(self) -> Emulator:
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.stop()

    # -- the rig ---------------------------------------------------------------------------------

    @property
    def virtual(self) -> bool:
        return self.options.lockstep_ticks is not None

    def advance(self, seconds: float, timeout: float = 30.0) -> None:
        """Virtual clock: let ``seconds`` of device time pass (whole ticks), and return once the
        device has run them."""
        from sigmascope.hardware.errors import RigError

        if not self.virtual:
            raise RigError("advance() moves the virtual clock: make the emulator with lockstep_ticks")
        with self._moved:
            self._target += int(round(seconds * self.options.tick_rate_hz))
            target = self._target
            if not self._moved.wait_for(lambda: self._tick > target or self._stop.is_set(), timeout):
                raise RigError(f"the emulator did not run {seconds} s of device time within {timeout} s")

    @property
    def now_us(self) -> int:
        """The device time: on the wall clock, the ticks run; on the virtual clock, where it was
        moved to (the tick at that instant has run, as the firmware's main loop runs it)."""
        ticks = self._target if self.virtual else self._tick
        return ticks * 1_000_000 // self.options.tick_rate_hz

    def sensors(self) -> Sensors:
        counts = self._counts_history[-1]
        window = self.options.velocity_window
        velocity = (counts - self._counts_history[0]) * self.options.tick_rate_hz // window
        measured = self._delay[0] + self.rng.normal(0.0, self.options.current_noise_ma)
        return Sensors(position=counts, velocity=velocity, measured_ma=int(round(measured)))

    def _run_tick(self) -> None:
        o = self.options
        now = self._tick * 1_000_000 // o.tick_rate_hz  # this tick's own time
        if o.reboot_at is not None and now >= o.reboot_at * 1e6 and not any(e == "reboot" for e, _ in self.events):
            self.device = self._boot()
            self.events.append(("reboot", now))
        was_tripped = self.device.status & p.WATCHDOG
        driven = self.device.tick(now)
        if self.device.status & p.WATCHDOG and not was_tripped:
            self.events.append(("watchdog", now))
        self._delay = self._delay[1:] + [driven]
        if driven == 0 and self.zero_current_us is None:
            self.zero_current_us = now
        elif driven != 0:
            self.zero_current_us = None
        self.pendulum.step(self._delay[0] / 1000.0, 1.0 / o.tick_rate_hz)
        counts = int(round(self.pendulum.phi / (2 * math.pi) * o.counts_per_rev))
        self._counts_history = self._counts_history[1:] + [counts]
        self._tick += 1

    def _stalled(self) -> bool:
        return stalled(self.options, self.now_us)

    def _send(self, frame: bytes) -> None:
        data = damaged(frame, self.options, self.rng, self.events, self.now_us)
        if data is None:
            return
        try:
            os.write(self._master, data)
        except OSError:
            pass

    def _unplug_due(self) -> bool:
        at = self.options.unplug_at
        return at is not None and not self.unplugged and self.now_us >= at * 1e6

    def _unplug(self) -> None:
        self.unplugged = True
        self.events.append(("unplugged", self.now_us))
        close(self._master, self._slave)
        self._master = self._slave = None

    def _catch_up(self) -> None:
        """Run the ticks that are due: by the wall clock, or up to the virtual clock's target
        (the device time is the number of ticks run)."""
        if self.virtual:
            with self._moved:
                while self._tick <= self._target:  # the tick at the target instant included
                    self._run_tick()
                self._moved.notify_all()
            return
        due = int((time.monotonic() - self._began) * self.options.tick_rate_hz)
        while self._tick < due:
            self._run_tick()

    def _run(self) -> None:
        o = self.options
        period = 1.0 / o.tick_rate_hz
        inbox = bytearray()  # read from the line and not yet taken by the firmware
        while not self._stop.is_set():
            self._catch_up()
            if self._unplug_due():
                self._unplug()
                inbox.clear()  # what the line had not delivered is lost with it
            if self.unplugged:  # the line is dead; the firmware goes on (its watchdog too)
                time.sleep(period)
                continue
            # Until the next tick is due (the virtual clock's come from advance() or a CMD: poll).
            wait = 0.002 if self.virtual else max(0.0, self._began + (self._tick + 1) * period - time.monotonic())
            if self._stalled():
                time.sleep(wait)
                continue
            if not inbox:
                ready, _, _ = select.select([self._master], [], [], wait)
                if not ready:
                    continue
                try:
                    inbox += os.read(self._master, 4096)
                except OSError:  # nobody has the port open: nothing to read
                    time.sleep(period)
                    continue
            self._take(inbox)
            self.device.rejected = self.receiver.rejected_total

    def _take(self, inbox: bytearray) -> None:
        """The firmware takes what the line brought, a frame (up to its delimiter) at a time, and
        answers each; it stops taking once it stalls or the line is unplugged (which, on the
        virtual clock, the control period after a CMD can bring about), as the firmware's main
        loop stops reading its UART."""
        while inbox and not self._stalled() and not self._unplug_due():
            end = inbox.find(0)
            frame = bytes(inbox[:end + 1] if end >= 0 else inbox)
            del inbox[:len(frame)]
            for message in self.receiver.frames(frame):
                self.last_received_us = self.now_us
                if isinstance(message, p.ProtocolError):  # a bad length is refused; noise is dropped
                    reply = self.device.refuse(message, self.now_us)
                    if reply is not None:
                        self._send(reply)
                    continue
                self._send(self.device.handle(message, self.now_us, self.sensors()))
                if self.virtual and message.kind == "CMD":  # lock-step: one control period passes
                    with self._moved:
                        self._target += self.options.lockstep_ticks
                    self._catch_up()  # before the next frame is taken
