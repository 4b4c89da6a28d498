"""The rig's device logic in Python, as the reference firmware implements it in C
(``hardware/firmware/device.c``): message handling, the current limit and slew, the watchdog,
the e-stop. The emulator runs it; docs/hardware-protocol.md states the rules.

Times are the device's clock in microseconds; currents in milliamps; positions in encoder
counts.
"""

from __future__ import annotations

from dataclasses import dataclass

from sigmascope.hardware import protocol as p

FIRMWARE_VERSION = 0x0100  # 1.0, as the C firmware
LATCHED = p.WATCHDOG | p.ESTOP | p.FAULT
NACK = {"unknown-type": 1, "length": 2, "not-armed": 3, "estop": 4, "value": 5, "latched": 6}


@dataclass
class Sensors:
    position: int  # the encoder's raw multi-turn count
    velocity: int  # counts per second
    measured_ma: int


class Device:
    """One board's state; ``handle`` answers a decoded message, ``tick`` runs a control tick."""

    def __init__(self, boot_id: int, counts_per_rev: int, board_limit_ma: int, tick_rate_hz: int):
        self.boot_id, self.counts_per_rev = boot_id, counts_per_rev
        self.board_limit_ma, self.tick_rate_hz = board_limit_ma, tick_rate_hz
        self.watchdog_ms, self.limit_ma, self.slew_ma_per_ms, self.stream_rate_hz = 50, board_limit_ma, 0, 0
        self.status = 0
        self.target_ma = self.applied_ma = 0
        self.ack_seq = self.seq = 0
        self.last_cmd_us = self.last_tick_us = 0
        self.zero_offset = 0
        self.rejected = 0

    def _frame(self, kind: str, now_us: int, **fields) -> bytes:
        frame = p.encode(kind, self.seq, now_us, **fields)
        self.seq = (self.seq + 1) & 0xFFFF
        return frame

    def state(self, now_us: int, sensors: Sensors) -> bytes:
        return self._frame("STATE", now_us, position=_i32(sensors.position - self.zero_offset),
                           velocity=_i32(sensors.velocity), measured_ma=_i16(sensors.measured_ma),
                           applied_ma=self.applied_ma, ack_seq=self.ack_seq, status=self.status)

    def _stop(self) -> None:
        self.target_ma = self.applied_ma = 0
        self.status &= ~p.ARMED

    def _nack(self, message: p.Message, reason: str, now_us: int) -> bytes:
        return self._frame("NACK", now_us, rejected_seq=message.seq, reason=NACK[reason])

    def refuse(self, error: p.ProtocolError, now_us: int) -> bytes | None:
        """The reply to a frame the receiver rejected: NACK "bad length" when its CRC holds and
        only its fields' length is wrong (the host sent it so, and its seq is trustworthy);
        None, no reply, to any other (it may be noise), as the firmware's rig_device_handle."""
        if error.reason != "length" or error.seq is None:
            return None
        return self._frame("NACK", now_us, rejected_seq=error.seq, reason=NACK["length"])

    def handle(self, message: p.Message, now_us: int, sensors: Sensors) -> bytes:
        """The reply frame (delimiter included) to one host message."""
        kind = message.kind
        if kind == "HELLO":
            return self._frame("INFO", now_us, protocol=p.PROTOCOL_VERSION, firmware=FIRMWARE_VERSION,
                               boot_id=self.boot_id, counts_per_rev=self.counts_per_rev,
                               current_limit_ma=self.board_limit_ma, tick_rate_hz=self.tick_rate_hz,
                               watchdog_ms=self.watchdog_ms, stream_rate_hz=self.stream_rate_hz, flags=0)
        if kind == "PING":
            return self._frame("PONG", now_us, token=message["token"])
        if kind == "CONFIG":
            if message["watchdog_ms"] == 0 or message["current_limit_ma"] == 0:
                return self._nack(message, "value", now_us)
            self.watchdog_ms = message["watchdog_ms"]
            self.limit_ma = min(message["current_limit_ma"], self.board_limit_ma)
            self.slew_ma_per_ms, self.stream_rate_hz = message["slew_ma_per_ms"], message["stream_rate_hz"]
        elif kind in ("ARM", "CMD"):
            if self.status & p.ESTOP:
                return self._nack(message, "estop", now_us)
            if self.status & LATCHED:
                return self._nack(message, "latched", now_us)
            if kind == "ARM":
                self.status |= p.ARMED
            elif not self.status & p.ARMED:
                return self._nack(message, "not-armed", now_us)
            else:
                wanted = message["current_ma"]
                clamped = max(-self.limit_ma, min(self.limit_ma, wanted))
                self.status = self.status | p.LIMITED if clamped != wanted else self.status & ~p.LIMITED
                self.target_ma = clamped
            self.last_cmd_us = now_us
        elif kind == "DISARM":
            self._stop()
        elif kind == "ZERO":
            self.zero_offset = sensors.position
            self.status |= p.ZEROED
        elif kind == "ESTOP":
            self._stop()
            self.status |= p.ESTOP
        elif kind == "CLEAR":
            self.status &= ~(LATCHED | p.LIMITED)
        else:  # a device-to-host type
            return self._nack(message, "unknown-type", now_us)
        self.ack_seq = message.seq
        return self.state(now_us, sensors)

    def tick(self, now_us: int) -> int:
        """Watchdog and slew at ``now_us``; the current to drive (mA)."""
        elapsed = (now_us - self.last_tick_us) & 0xFFFFFFFF
        self.last_tick_us = now_us
        if self.status & p.ARMED and ((now_us - self.last_cmd_us) & 0xFFFFFFFF) > self.watchdog_ms * 1000:
            self._stop()
            self.status |= p.WATCHDOG
        if not self.status & p.ARMED:
            self.applied_ma = 0
            return 0
        step = self.target_ma - self.applied_ma
        if self.slew_ma_per_ms:
            most = self.slew_ma_per_ms * elapsed // 1000
            step = max(-most, min(most, step))
        self.applied_ma += step
        return self.applied_ma


def _i32(value: int) -> int:
    return (value + 2**31) % 2**32 - 2**31


def _i16(value: int) -> int:
    return max(-(2**15), min(2**15 - 1, value))
