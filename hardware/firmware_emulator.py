"""The reference firmware in the loop: the board's own C code (``firmware/main_example.c``'s main
loop, ``protocol.c``, ``device.c``) built for this computer with a host port of its hardware
functions (``firmware/host_hal.c``: a raw pseudo-terminal for the UART, the pendulum's physics
in C for the motor and encoder), run as a process of its own.

``build()`` compiles it with the system's C compiler (``$CC``, else ``cc``, ``gcc`` or
``clang``), once: the program is kept in the cache folder under a name made of a hash of the
sources, the compiler and its flags, so an edit to any source builds it again and an unchanged
tree never does. The folder is ``$SIGMASCOPE_CACHE_DIR/firmware`` when that variable is set
(the tests' session cache), else ``~/.cache/sigmascope/firmware`` (``$XDG_CACHE_HOME``).

``FirmwareEmulator(options)`` runs it: the same physics and sensors as the Python emulator
(``hardware.emulator``: RK4 at 1 kHz, 14-bit encoder, current noise, actuation delay, the
rig model's parameters) and the same firmware rules, which are now the firmware's own. The
faults: ``stall_at``, ``stall_for`` and ``unplug_at`` by the program's port of the UART, in the
device's own time, on either clock (``firmware/host_hal.c``), as the Python emulator times
them; ``reboot_at`` (a signal makes the board reset: new boot id, disarmed, zero lost; on the
wall clock only); the corruption and loss of the frames the device sends (``corrupt_rate``,
``drop_rate``) by a relay in front of the firmware's port (``fault_relay``), whose
pseudo-terminal is then the one the host opens.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from sigmascope.hardware import FIRMWARE
from sigmascope.hardware.emulator import EmulatorOptions
from sigmascope.hardware.errors import RigError
from sigmascope.hardware.fault_relay import FaultRelay

SOURCES = ("protocol.h", "protocol.c", "device.h", "device.c", "main_example.c", "host_hal.c")
FIRMWARE_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")  # the board's code, as its unit tests build it
HOST_FLAGS = ("-std=gnu11", "-O2", "-Wall", "-Wextra")  # the host port uses POSIX and Linux calls
START_TIMEOUT = 30.0  # s for the program to open its pseudo-terminal


def compiler() -> str:
    """The C compiler to build with, or a RigError saying how to get one."""
    wanted = os.environ.get("CC")
    for name in ([wanted] if wanted else []) + ["cc", "gcc", "clang"]:
        found = shutil.which(name)
        if found:
            return found
    raise RigError("the firmware emulator is built from C and no C compiler was found (tried $CC, cc, gcc, clang); "
                   "install one (Debian: apt-get install gcc libc6-dev) or use the Python emulator (no --firmware)")


def cache_folder() -> Path:
    session = os.environ.get("SIGMASCOPE_CACHE_DIR")
    if session:
        return Path(session) / "firmware"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sigmascope" / "firmware"


def build(folder: Path | None = None) -> Path:
    """The emulator program, built now if no build of these sources is in ``folder``."""
    cc = compiler()
    digest = hashlib.sha256("\0".join([cc, *FIRMWARE_FLAGS, *HOST_FLAGS]).encode())
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (FIRMWARE / name).read_bytes())
    folder = Path(folder) if folder is not None else cache_folder()
    program = folder / f"rig-firmware-emulator-{digest.hexdigest()[:16]}"
    if program.exists():
        return program
    try:
        folder.mkdir(parents=True, exist_ok=True)
        scratch = Path(tempfile.mkdtemp(dir=folder, prefix=".build-"))
    except OSError as error:
        raise RigError(f"cannot build the firmware emulator in {folder}: {error.strerror}") from None
    try:
        # main_example.c's call of rig_device_init goes through the host port (it reports the device's state).
        steps = [[cc, *FIRMWARE_FLAGS, "-Drig_device_init=host_rig_device_init", "-c", "main_example.c",
                  "-o", str(scratch / "main.o")],
                 [cc, *FIRMWARE_FLAGS, "-c", "protocol.c", "-o", str(scratch / "protocol.o")],
                 [cc, *FIRMWARE_FLAGS, "-c", "device.c", "-o", str(scratch / "device.o")],
                 [cc, *HOST_FLAGS, "host_hal.c", *(str(scratch / f"{o}.o") for o in ("main", "protocol", "device")),
                  "-lm", "-o", str(scratch / "program")]]
        for step in steps:
            done = subprocess.run(step, cwd=FIRMWARE, capture_output=True, text=True, timeout=300)
            if done.returncode:
                raise RigError(f"building the firmware emulator failed ({' '.join(step[:2])} ...):\n"
                               + "\n".join(done.stderr.strip().splitlines()[:20]))
        os.replace(scratch / "program", program)  # atomic: a concurrent build finds a whole program or none
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return program


def _arguments(options: EmulatorOptions) -> list[str]:
    """The program's command line for ``options``, or a RigError for what the firmware build fixes."""
    fixed = {"tick_rate_hz": 1000, "counts_per_rev": 16384, "board_limit_ma": 1000}  # main_example.c's constants
    for name, value in fixed.items():
        if getattr(options, name) != value:
            raise RigError(f"the firmware emulator runs the board's {name} = {value} (main_example.c); "
                           f"{name} = {getattr(options, name)} needs the Python emulator")
    if options.lockstep_ticks is not None and options.reboot_at is not None:
        raise RigError("reboot_at: the firmware emulator times a reboot on the wall clock; on the virtual clock "
                       "(lock-step) use the Python emulator for it")
    rig = options.rig
    clock = [] if options.lockstep_ticks is None else ["--lockstep-ticks", str(int(options.lockstep_ticks))]
    line = {"--stall-at": options.stall_at, "--stall-for": options.stall_for if options.stall_at is not None else None,
            "--unplug-at": options.unplug_at}  # seconds of device time, as the Python emulator's
    faults = [item for flag, value in line.items() if value is not None for item in (flag, repr(float(value)))]
    values = {"--seed": options.seed, "--noise-ma": options.current_noise_ma, "--delay-ticks": options.delay_ticks,
              "--velocity-window": options.velocity_window, "--mass": rig.mass, "--length": rig.length,
              "--inertia": rig.inertia, "--gravity": rig.gravity, "--torque-constant": rig.torque_constant,
              "--viscous-friction": rig.viscous_friction, "--coulomb-friction": rig.coulomb_friction,
              "--coulomb-smoothing": options.coulomb_smoothing}
    return clock + faults + [str(item) for flag, value in values.items() for item in (flag, repr(float(value)))]


class FirmwareEmulator:
    """The firmware emulator's process: ``start()`` builds (if needed) and starts it and returns
    the pseudo-terminal's path (also ``path``); ``stop()`` ends it and returns its closing
    report (also ``report``): ``device_time_us``, ``watchdog_us`` (the device times at which the
    watchdog tripped), ``last_received_us``, ``zero_current_us``, ``rejected_frames``,
    ``reboots``, ``unplugged_us`` (None: never). With corrupt or lost frames, ``path`` is the
    relay's port. ``events`` is what happened, as the Python emulator's."""

    def __init__(self, options: EmulatorOptions = EmulatorOptions(), program: Path | None = None):
        self.options, self.arguments = options, _arguments(options)
        self.program = program
        self.process: subprocess.Popen | None = None
        self.path: str | None = None
        self.report: dict | None = None
        self.relay: FaultRelay | None = None
        self._reboot: threading.Timer | None = None

    @property
    def events(self) -> list[tuple[str, int]]:
        """What happened, with device times in us, as the Python emulator's ``events``: what the
        fault relay did to the frames (as it happens), and once stopped, from the firmware's
        report, the unplug and the watchdog's trips; in time order."""
        events = list(self.relay.events) if self.relay is not None else []
        report = self.report or {}
        if report.get("unplugged_us") is not None:
            events.append(("unplugged", report["unplugged_us"]))
        events += [("watchdog", at) for at in report.get("watchdog_us", [])]
        return sorted(events, key=lambda event: event[1])

    def start(self) -> str:
        self.program = self.program or build()
        epoch = time.monotonic()  # the device's clock starts within a few ms of this
        virtual = self.options.lockstep_ticks is not None  # its clock is moved through stdin
        self.process = subprocess.Popen([str(self.program), *self.arguments],
                                        stdin=subprocess.PIPE if virtual else subprocess.DEVNULL,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready = threading.Event()
        threading.Thread(target=lambda: (ready.wait(START_TIMEOUT) or self.process.kill()), daemon=True).start()
        line = self.process.stdout.readline().strip()
        ready.set()
        if not line.startswith("/dev/"):  # (the line is the firmware's own port)
            self.process.kill()
            _, error = self.process.communicate(timeout=10)
            raise RigError(f"the firmware emulator did not start: {(error or line).strip()[:500]}")
        self.path = line
        o = self.options
        if o.corrupt_rate or o.drop_rate:  # (the stall and the unplug are the firmware's port's, in device time)
            self.relay = FaultRelay(line, dataclasses.replace(o, stall_at=None, unplug_at=None), epoch)
            self.path = self.relay.start()
        if self.options.reboot_at is not None:  # the board's reset, as the Python emulator's reboot_at
            self._reboot = threading.Timer(self.options.reboot_at, self._send, (signal.SIGUSR1,))
            self._reboot.daemon = True
            self._reboot.start()
        return self.path

    def advance(self, seconds: float, timeout: float = 30.0) -> int:
        """Virtual clock: let ``seconds`` of device time pass and return, once the firmware has
        run the ticks up to then, the device time (us)."""
        import select

        if self.options.lockstep_ticks is None or self.process is None:
            raise RigError("advance() moves a running firmware emulator's virtual clock (lockstep_ticks)")
        self.process.stdin.write(f"advance {int(round(seconds * 1e6))}\n")
        self.process.stdin.flush()
        ready, _, _ = select.select([self.process.stdout], [], [], timeout)
        line = self.process.stdout.readline().strip() if ready else ""
        if not line.startswith("at "):
            raise RigError(f"the firmware emulator did not run {seconds} s of device time within {timeout} s")
        return int(line.split()[1])

    def _send(self, number) -> None:
        if self.process is not None and self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.process.send_signal(number)

    def stop(self) -> dict | None:
        if self.process is None:
            return self.report
        if self._reboot is not None:
            self._reboot.cancel()
        if self.relay is not None:
            self.relay.stop()
        self._send(signal.SIGTERM)
        try:
            _, error = self.process.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            _, error = self.process.communicate()
        lines = [line for line in (error or "").splitlines() if line.startswith("{")]
        self.report = json.loads(lines[-1]) if lines else None
        self.process = None
        return self.report

    def __enter__(self) -> FirmwareEmulator:
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.stop()
