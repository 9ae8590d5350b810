"""The serial protocol between the arm commander and the arm board (firmware/arm/).

Frame: `A5 | type | seq (u16 LE) | len | payload[len] | crc (u16 LE)`, the CRC-16/CCITT-FALSE
(poly 0x1021, init 0xFFFF) over type..payload. Joint angles travel as int16 centidegrees,
little endian, in ARM_JOINTS order. The same frames are checked byte for byte by the
firmware's host tests (`tests/fixtures/arm/golden_frames.json`).

| type | dir | payload |
|---|---|---|
| 0x01 CMD | host → board | 6 × int16 centidegrees |
| 0x02 STOP | host → board | none: release all outputs now |
| 0x81 ACK | board → host | u16 acked seq, u8 result (0 ok, 1 clamped by the board's limits) |
| 0x82 STATE | board → host | 6 × int16 centideg as set, u8 flags (bit0 watchdog, bit1 stop) |
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

SOF = 0xA5
CMD = 0x01
STOP = 0x02
ACK = 0x81
STATE = 0x82
MAX_PAYLOAD = 32
N_JOINTS = 6
FLAG_WATCHDOG = 0x01
FLAG_STOPPED = 0x02
ACK_OK = 0
ACK_CLAMPED = 1


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def encode(kind: int, seq: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = struct.pack("<BHB", kind, seq & 0xFFFF, len(payload)) + payload
    return bytes([SOF]) + body + struct.pack("<H", crc16(body))


def centideg(joints_deg: Sequence[float]) -> tuple[int, ...]:
    if len(joints_deg) != N_JOINTS:
        raise ValueError(f"expected {N_JOINTS} joints, got {len(joints_deg)}")
    out = tuple(round(x * 100.0) for x in joints_deg)
    if any(not -18000 <= c <= 18000 for c in out):
        raise ValueError(f"joint angle out of ±180°: {joints_deg}")
    return out


def encode_command(seq: int, joints_deg: Sequence[float]) -> bytes:
    return encode(CMD, seq, struct.pack("<6h", *centideg(joints_deg)))


def encode_stop(seq: int) -> bytes:
    return encode(STOP, seq)


def encode_ack(seq: int, acked: int, result: int) -> bytes:
    return encode(ACK, seq, struct.pack("<HB", acked & 0xFFFF, result))


def encode_state(seq: int, joints_deg: Sequence[float], flags: int) -> bytes:
    return encode(STATE, seq, struct.pack("<6hB", *centideg(joints_deg), flags))


@dataclass(frozen=True)
class Frame:
    kind: int
    seq: int
    payload: bytes

    def joints_deg(self) -> tuple[float, ...]:
        """The six angles of a CMD or STATE frame."""
        return tuple(c / 100.0 for c in struct.unpack_from("<6h", self.payload))

    def ack(self) -> tuple[int, int]:
        acked, result = struct.unpack("<HB", self.payload)
        return int(acked), int(result)

    def flags(self) -> int:
        return self.payload[12]


_EXPECTED_LEN = {CMD: 12, STOP: 0, ACK: 3, STATE: 13}


@dataclass
class FrameParser:
    """Byte-at-a-time parser that resynchronises on the next SOF after any error."""

    errors: dict[str, int] = field(default_factory=dict)
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[Frame]:
        self._buf.extend(data)
        out: list[Frame] = []
        while True:
            start = self._buf.find(SOF)
            if start < 0:
                if self._buf:
                    self._count("noise")
                self._buf.clear()
                return out
            if start:
                self._count("noise")
                del self._buf[:start]
            if len(self._buf) < 5:
                return out
            kind, seq, n = struct.unpack_from("<BHB", self._buf, 1)
            if kind not in _EXPECTED_LEN or _EXPECTED_LEN[kind] != n:
                self._count("bad_length" if kind in _EXPECTED_LEN else "unknown_type")
                del self._buf[:1]
                continue
            total = 1 + 4 + n + 2
            if len(self._buf) < total:
                return out
            body = bytes(self._buf[1 : 5 + n])
            (crc,) = struct.unpack_from("<H", self._buf, 5 + n)
            if crc != crc16(body):
                self._count("bad_crc")
                del self._buf[:1]
                continue
            out.append(Frame(kind, seq, body[4:]))
            del self._buf[:total]

    def _count(self, reason: str) -> None:
        self.errors[reason] = self.errors.get(reason, 0) + 1
