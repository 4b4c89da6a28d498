"""The serial protocol between the host and a pendulum rig's microcontroller (the specification a
firmware author implements is docs/hardware-protocol.md; ``hardware/firmware/`` is the
reference device side in C).

On the wire, a frame is COBS(payload + crc) followed by one zero byte:

- payload = type (u8), seq (u16), timestamp (u32, the sender's clock in microseconds,
  wrapping), then the message's fields;
- crc = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) of the
  payload, appended little-endian;
- COBS (Cheshire & Baker 1999) removes every zero byte, so the zero delimits frames and a
  receiver resynchronizes at the next zero after any corruption.

Every integer is little-endian; there are no floats (a cheap microcontroller needs none):
positions in encoder counts, velocities in counts per second, currents in milliamps, times in
microseconds or milliseconds as named.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

PROTOCOL_VERSION = 1
HEADER = struct.Struct("<BHI")  # type, seq, timestamp_us
CRC = struct.Struct("<H")
MAX_PAYLOAD = 64  # bytes; the longest message (INFO) is 25


class ProtocolError(ValueError):
    """A frame that cannot be decoded; ``reason`` is one of REASONS (what decoders count).
    ``seq`` is the frame's seq when its CRC holds (an unknown type, a wrong length): the sender
    sent it so, and a device can refuse it by that seq; None when the frame may be noise."""

    def __init__(self, reason: str, detail: str = "", seq: int | None = None):
        self.reason, self.seq = reason, seq
        super().__init__(f"{reason}: {detail}" if detail else reason)


REASONS = ("cobs", "short", "crc", "unknown-type", "length", "overlong")


# -- CRC-16/CCITT-FALSE ------------------------------------------------------------------------


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``: crc16(b"123456789") == 0x29B1."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


# -- COBS ----------------------------------------------------------------------------------------


def cobs_encode(data: bytes) -> bytes:
    """Consistent overhead byte stuffing: ``data`` with no zero byte left (one byte more per 254).
    A run of 254 non-zero bytes that ends the data ends the encoding too (no empty block after
    it), as in the usual reference encoder."""
    out = bytearray([0])
    code_index, code = 0, 1
    for position, byte in enumerate(data):
        if byte:
            out.append(byte)
            code += 1
        if not byte or code == 0xFF:
            out[code_index] = code
            code = 1
            if not byte or position + 1 < len(data):
                code_index = len(out)
                out.append(0)
            else:
                return bytes(out)
    out[code_index] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """The inverse of ``cobs_encode``; ``ProtocolError`` if ``data`` is not a COBS block."""
    out = bytearray()
    index = 0
    while index < len(data):
        code = data[index]
        if code == 0:
            raise ProtocolError("cobs", "a zero byte inside a frame")
        end = index + code
        if end > len(data):
            raise ProtocolError("cobs", "a block runs past the frame")
        block = data[index + 1:end]
        if 0 in block:
            raise ProtocolError("cobs", "a zero byte inside a frame")
        out += block
        index = end
        if code < 0xFF and index < len(data):
            out.append(0)
    return bytes(out)


# -- messages ------------------------------------------------------------------------------------

# Status bits of STATE.
ARMED, WATCHDOG, ESTOP, FAULT, LIMITED, ZEROED = 1, 2, 4, 8, 16, 32

# NACK reasons (FAULT codes: docs/hardware-protocol.md). A device refuses a frame whose CRC
# holds but whose fields' length is not its type's with "bad length" (2): a corrupted frame
# fails its CRC (the CRC is checked before the length), so such a frame is the host's own, and
# its seq can be trusted. Frames that may be noise (broken COBS, short, a wrong CRC, overlong)
# get no reply, and neither does a type no message has ("unknown type", 1, is a device-to-host
# type sent to the device).
NACK_REASONS = {1: "unknown type", 2: "bad length", 3: "not armed", 4: "estop latched", 5: "bad value",
                6: "watchdog latched"}


@dataclass(frozen=True)
class Kind:
    """One message type: its id, who sends it, and its fields (struct format, names)."""

    name: str
    type_id: int
    sender: str  # "host" or "device"
    layout: str  # struct format of the fields, little-endian, after the header
    fields: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        return struct.calcsize("<" + self.layout)


KINDS = (
    Kind("HELLO", 0x01, "host", "H", ("protocol",)),
    Kind("INFO", 0x02, "device", "HHIIHHHHB",
         ("protocol", "firmware", "boot_id", "counts_per_rev", "current_limit_ma", "tick_rate_hz",
          "watchdog_ms", "stream_rate_hz", "flags")),
    Kind("CONFIG", 0x03, "host", "HHHH", ("watchdog_ms", "current_limit_ma", "slew_ma_per_ms", "stream_rate_hz")),
    Kind("ARM", 0x04, "host", ""),
    Kind("DISARM", 0x05, "host", ""),
    Kind("CMD", 0x06, "host", "h", ("current_ma",)),
    Kind("STATE", 0x07, "device", "iihhHH",
         ("position", "velocity", "measured_ma", "applied_ma", "ack_seq", "status")),
    Kind("ZERO", 0x08, "host", ""),
    Kind("ESTOP", 0x09, "host", ""),
    Kind("CLEAR", 0x0A, "host", ""),
    Kind("PING", 0x0B, "host", "I", ("token",)),
    Kind("PONG", 0x0C, "device", "I", ("token",)),
    Kind("NACK", 0x0D, "device", "HB", ("rejected_seq", "reason")),
    Kind("FAULT", 0x0E, "device", "B", ("code",)),
)
BY_NAME = {kind.name: kind for kind in KINDS}
BY_ID = {kind.type_id: kind for kind in KINDS}


@dataclass(frozen=True)
class Message:
    """A decoded message: its kind's name, the header's seq and timestamp, and its fields."""

    kind: str
    seq: int
    timestamp_us: int
    fields: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> int:
        return self.fields[name]


def encode(kind: str, seq: int, timestamp_us: int, **fields: int) -> bytes:
    """One frame on the wire, delimiter included."""
    spec = BY_NAME[kind]
    missing = set(spec.fields) - set(fields)
    extra = set(fields) - set(spec.fields)
    if missing or extra:
        raise ValueError(f"{kind} takes fields {', '.join(spec.fields) or 'none'}")
    payload = HEADER.pack(spec.type_id, seq & 0xFFFF, timestamp_us & 0xFFFFFFFF)
    payload += struct.pack("<" + spec.layout, *(fields[name] for name in spec.fields))
    return cobs_encode(payload + CRC.pack(crc16(payload))) + b"\x00"


def decode(frame: bytes) -> Message:
    """A frame without its delimiter, to a message; ``ProtocolError`` for anything wrong."""
    raw = cobs_decode(frame)
    if len(raw) < HEADER.size + CRC.size:
        raise ProtocolError("short", f"{len(raw)} bytes, less than a header and a CRC")
    payload, (crc,) = raw[:-CRC.size], CRC.unpack(raw[-CRC.size:])
    if crc16(payload) != crc:
        raise ProtocolError("crc", f"0x{crc:04x} received, 0x{crc16(payload):04x} computed")
    type_id, seq, timestamp = HEADER.unpack(payload[:HEADER.size])
    spec = BY_ID.get(type_id)
    if spec is None:
        raise ProtocolError("unknown-type", f"0x{type_id:02x}", seq=seq)
    body = payload[HEADER.size:]
    if len(body) != spec.size:
        raise ProtocolError("length", f"{spec.name} has {spec.size} bytes of fields, got {len(body)}", seq=seq)
    values = struct.unpack("<" + spec.layout, body)
    return Message(spec.name, seq, timestamp, dict(zip(spec.fields, values)))


@dataclass
class Decoder:
    """Splits a byte stream into messages at zero bytes, counting what it had to throw away.

    ``feed(data)`` yields each message as soon as its delimiter arrives; a bad frame is counted
    in ``rejected`` (by ``ProtocolError.reason``) and skipped, and decoding resumes at the next delimiter. A frame
    longer than any valid one is dropped without waiting for its end to be buffered forever.
    ``frames(data)`` is the same, yielding each bad frame's ``ProtocolError`` too, in its place
    in the stream (a device answers some of them: ``device.Device.refuse``).
    """

    rejected: dict[str, int] = field(default_factory=dict)
    accepted: int = 0
    _buffer: bytearray = field(default_factory=bytearray)
    _overflowed: bool = False

    def feed(self, data: bytes) -> Iterator[Message]:
        for item in self.frames(data):
            if isinstance(item, Message):
                yield item

    def frames(self, data: bytes) -> Iterator[Message | ProtocolError]:
        for byte in data:
            if byte != 0:
                if len(self._buffer) < 2 * MAX_PAYLOAD:
                    self._buffer.append(byte)
                else:
                    self._overflowed = True
                continue
            frame, overflowed = bytes(self._buffer), self._overflowed
            self._buffer.clear()
            self._overflowed = False
            if not frame and not overflowed:
                continue  # an idle delimiter
            if overflowed:
                self._reject("overlong")
                yield ProtocolError("overlong", f"more than {2 * MAX_PAYLOAD} bytes")
                continue
            try:
                message = decode(frame)
            except ProtocolError as error:
                self._reject(error.reason)
                yield error
                continue
            self.accepted += 1
            yield message

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

