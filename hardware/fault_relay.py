"""Line faults in front of any rig's port: a relay that opens the device's port as a host would,
offers a pseudo-terminal of its own to the real host, and passes bytes between the two, doing to
them what a bad cable or a stalled board does. The firmware emulator (``firmware_emulator``)
puts it in front of the C firmware, so the faults the Python emulator has built in reach the
board's own code too. The rules are the Python emulator's (``emulator.damaged``, ``stalled``):

- ``corrupt_rate`` and ``drop_rate``: each whole frame the device sends (up to its zero
  delimiter) is lost or has bytes of its body altered;
- ``stall_at``, ``stall_for``: the firmware stops reading: what the host sends meanwhile waits in
  the relay, and reaches the device when the stall ends;
- ``unplug_at``: the host's side of the line goes dead (the relay closes its pseudo-terminal);
  the device goes on, its watchdog too.

When the device's side goes dead (the firmware emulator unplugs its own line, in its own time),
the relay closes the host's side too, so the host sees the unplug through it.

The firmware emulator has the firmware's port do the stall and the unplug, on the device's own
clock; the relay does only the frames' corruption and loss for it.

Times are seconds since ``epoch`` (a ``time.monotonic()`` value: the device's start), which is
the device's clock to within the few milliseconds its process took to start. ``events`` lists
what the relay did, with those times in microseconds, as the Python emulator's ``events`` do.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import numpy as np

from sigmascope.hardware.emulator import EmulatorOptions, close, damaged, raw_pty, stalled
from sigmascope.hardware.errors import RigError


class FaultRelay:
    """``start()`` opens ``device_path`` and the host's pseudo-terminal and returns the latter's
    path (also ``path``); ``stop()`` ends the relay."""

    def __init__(self, device_path: str, options: EmulatorOptions, epoch: float):
        self.device_path, self.options, self.epoch = device_path, options, epoch
        self.rng = np.random.default_rng(options.seed)
        self.events: list[tuple[str, int]] = []
        self.path: str | None = None
        self.unplugged = False
        self._device = self._master = self._slave = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def now_us(self) -> int:
        return int((time.monotonic() - self.epoch) * 1e6)

    def start(self) -> str:
        try:
            self._device = os.open(self.device_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as error:
            raise RigError(f"the fault relay cannot open {self.device_path}: {error.strerror}") from None
        tty.setraw(self._device)
        self._master, self._slave, self.path = raw_pty()
        self._thread = threading.Thread(target=self._run, name="rig-fault-relay", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self._close_host()
        close(self._device)
        self._device = None

    def _close_host(self) -> None:
        close(self._master, self._slave)
        self._master = self._slave = None

    def _write(self, fd, data: bytes) -> None:
        try:
            os.write(fd, data)
        except OSError:  # a full buffer or a closed side loses the bytes, as a line would
            pass

    def _run(self) -> None:
        o = self.options
        from_device, to_device = bytearray(), bytearray()
        while not self._stop.is_set():
            now = self.now_us
            if o.unplug_at is not None and not self.unplugged and now >= o.unplug_at * 1e6:
                self.unplugged = True
                self.events.append(("unplugged", now))
                self._close_host()
            watched = [self._device] + ([self._master] if self._master is not None else [])
            ready, _, _ = select.select(watched, [], [], 0.001)
            if self._device in ready:
                try:
                    data = os.read(self._device, 4096)
                except BlockingIOError:
                    data = None
                except OSError:
                    data = b""
                if data == b"":  # readable with nothing to read: the device's side was closed
                    self._close_host()
                    return
                from_device += data or b""
                while b"\x00" in from_device:  # whole frames, each lost, damaged or passed on
                    end = from_device.index(b"\x00") + 1
                    frame, from_device = bytes(from_device[:end]), from_device[end:]
                    data = damaged(frame, o, self.rng, self.events, now)
                    if data is not None and self._master is not None:
                        self._write(self._master, data)
            if self._master is not None and self._master in ready:
                try:
                    to_device += os.read(self._master, 4096)
                except OSError:  # nobody has the host's side open
                    time.sleep(0.001)
            if to_device and not stalled(o, now):
                self._write(self._device, bytes(to_device))
                to_device.clear()
