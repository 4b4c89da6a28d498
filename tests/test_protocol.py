"""The rig's serial protocol in Python against the shared test vectors (hardware/test_vectors.txt),
the standard library's CRC, and a stream of frames cut and corrupted at random."""

import binascii
import struct
from pathlib import Path

import numpy as np
import pytest

from sigmascope.hardware import protocol as p

VECTORS = Path(__file__).resolve().parent.parent / "hardware" / "test_vectors.txt"


def vectors(kind):
    rows = []
    for line in VECTORS.read_text().splitlines():
        if line and not line.startswith("#") and line.split()[0] == kind:
            _, given, expected = line.split()
            rows.append((b"" if given == "-" else bytes.fromhex(given), expected))
    assert rows, kind
    return rows


def test_crc_matches_the_vectors_and_the_standard_librarys_crc_hqx():
    for data, expected in vectors("crc"):
        assert p.crc16(data) == int(expected, 16)
    assert p.crc16(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE
    rng = np.random.default_rng(0)
    for size in (1, 7, 64, 300):
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        assert p.crc16(data) == binascii.crc_hqx(data, 0xFFFF)  # the same polynomial, init 0xFFFF


def test_cobs_matches_the_vectors_and_round_trips_without_zeros():
    for data, expected in vectors("cobs"):
        assert p.cobs_encode(data).hex() == expected
        assert p.cobs_decode(bytes.fromhex(expected)) == data
    rng = np.random.default_rng(1)
    for size in (0, 1, 253, 254, 255, 600):
        data = (rng.integers(0, 4, size) * rng.integers(0, 256, size)).astype(np.uint8).tobytes()  # many zeros
        encoded = p.cobs_encode(data)
        assert 0 not in encoded and p.cobs_decode(encoded) == data
        assert len(encoded) <= len(data) + 1 + len(data) // 254


def test_frames_on_the_wire_match_the_vectors_both_ways():
    for payload, expected in vectors("frame"):
        wire = p.cobs_encode(payload + struct.pack("<H", p.crc16(payload))) + b"\x00"
        assert wire.hex() == expected
        message = p.decode(bytes.fromhex(expected)[:-1])
        spec = p.BY_NAME[message.kind]
        assert payload == p.HEADER.pack(spec.type_id, message.seq, message.timestamp_us) + struct.pack(
            "<" + spec.layout, *(message[name] for name in spec.fields))
        assert p.encode(message.kind, message.seq, message.timestamp_us, **message.fields).hex() == expected


def test_bad_frames_are_rejected_with_their_reason():
    for wire, reason in vectors("bad"):
        with pytest.raises(p.ProtocolError) as raised:
            p.decode(wire)
        assert raised.value.reason == reason


@pytest.mark.parametrize("kind", p.KINDS, ids=lambda kind: kind.name)
def test_every_message_carries_its_fields_at_their_limits(kind):
    limits = {"h": (-(2**15), 2**15 - 1), "H": (0, 2**16 - 1), "i": (-(2**31), 2**31 - 1), "I": (0, 2**32 - 1),
              "B": (0, 255)}
    for pick in (0, 1):
        fields = {name: limits[code][pick] for name, code in zip(kind.fields, kind.layout)}
        message = p.decode(p.encode(kind.name, 0xFFFF * pick, 0xFFFFFFFF * pick, **fields)[:-1])
        assert (message.kind, message.fields) == (kind.name, fields)
    assert len({k.type_id for k in p.KINDS}) == len(p.KINDS)
    assert p.HEADER.size + max(k.size for k in p.KINDS) + 2 <= p.MAX_PAYLOAD


def test_a_stream_cut_anywhere_and_corrupted_loses_only_the_corrupted_frames():
    rng = np.random.default_rng(2)
    frames = [p.encode("STATE", seq, seq * 1000, position=int(rng.integers(-1e6, 1e6)), velocity=seq, measured_ma=-seq,
                       applied_ma=seq, ack_seq=seq - 1, status=p.ARMED) for seq in range(1, 301)]
    corrupted = set(rng.choice(300, 30, replace=False).tolist())
    stream = bytearray(b"\x00\x00")  # a receiver may start mid-line: idle delimiters are fine
    for index, frame in enumerate(frames):
        frame = bytearray(frame)
        if index in corrupted:
            position = int(rng.integers(0, len(frame) - 1))
            frame[position] = (frame[position] + int(rng.integers(1, 255))) % 256 or 1  # never a new delimiter
        stream += frame
    decoder = p.Decoder()
    received = []
    cuts = np.sort(rng.integers(0, len(stream), 200))
    for piece in np.split(np.frombuffer(bytes(stream), np.uint8), cuts):
        received += list(decoder.feed(piece.tobytes()))
    seqs = [m.seq for m in received]
    assert set(seqs) == {i + 1 for i in range(300) if i not in corrupted}
    assert decoder.rejected_total == len(corrupted) and decoder.accepted == 270
    assert set(decoder.rejected) <= set(p.REASONS)


def test_an_endless_frame_is_dropped_not_buffered():
    decoder = p.Decoder()
    assert list(decoder.feed(b"\x01" * 10_000 + b"\x00" + p.encode("PONG", 1, 1, token=5))) == [
        p.Message("PONG", 1, 1, {"token": 5})]
    assert decoder.rejected == {"overlong": 1}


def test_a_frame_of_the_wrong_length_under_a_good_crc_carries_its_seq_and_noise_does_not():
    """A wrong length is found after the CRC holds, so the frame is its sender's and its seq can be
    trusted (a device refuses it by that seq: NACK 2); a frame that fails its CRC may be noise and
    has none. ``Decoder.frames`` gives each rejection in its place in the stream."""
    payload = p.HEADER.pack(p.BY_NAME["PING"].type_id, 0xBEEF, 0) + b"\x01\x02"  # PING has 4 bytes of fields
    wrong_length = p.cobs_encode(payload + struct.pack("<H", p.crc16(payload)))
    with pytest.raises(p.ProtocolError) as raised:
        p.decode(wrong_length)
    assert (raised.value.reason, raised.value.seq) == ("length", 0xBEEF)
    corrupted = bytearray(wrong_length)
    corrupted[3] ^= 0x01
    with pytest.raises(p.ProtocolError) as raised:
        p.decode(bytes(corrupted))
    assert (raised.value.reason, raised.value.seq) == ("crc", None)
    decoder = p.Decoder()
    stream = bytes(corrupted) + b"\x00" + wrong_length + b"\x00" + p.encode("PONG", 1, 1, token=5)
    items = list(decoder.frames(stream))
    assert [(type(item).__name__, getattr(item, "reason", None), getattr(item, "seq", None)) for item in items] == [
        ("ProtocolError", "crc", None), ("ProtocolError", "length", 0xBEEF), ("Message", None, 1)]
    assert decoder.rejected == {"crc": 1, "length": 1} and decoder.accepted == 1
