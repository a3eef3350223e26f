"""Horizon framing (spec §2): a pure encoder and a push parser, no I/O.

Frame layout (all integers little-endian)::

    0     1    2         3        4..7       8      9..10  11   12..      last 2
    SOH   LEN  ~LEN      VERSION  TIMESTAMP  FLAGS  TYPE   STX  PAYLOAD   CRC16
    0xAA  N+11 0xFF-LEN  0x00     u32        0/1    u16    0x55 N bytes   over 0..11+N

:class:`HorizonParser` validates every frame as spec §2.3 requires and, on any failure, drops
*one* byte and rescans, so an ``0xAA`` inside a rejected candidate is never lost (the C++
receiver skips the whole bad header; the spec recommends this stricter resync). It never raises
on input: noise only moves its counters. :func:`decode_frame` is the strict one-frame form that
raises :class:`~drivers.errors.ProtocolError` naming the byte offset.

Message payloads are in :mod:`drivers.husky.horizon_messages`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from drivers.errors import ProtocolError
from drivers.husky.crc import crc16

__all__ = [
    "FLAG_ACK_REQUESTED",
    "FLAG_NO_ACK",
    "HEADER_LEN",
    "MAX_FRAME_LEN",
    "MIN_FRAME_LEN",
    "SOH",
    "STX",
    "HorizonFrame",
    "HorizonParser",
    "ParserCounters",
    "decode_frame",
    "encode_frame",
]

SOH = 0xAA
STX = 0x55
HEADER_LEN = 12
CRC_LEN = 2
MIN_FRAME_LEN = HEADER_LEN + CRC_LEN
#: the reference library's cap on a whole frame (``MAX_MSG_LENGTH``); LEN alone would allow 258
MAX_FRAME_LEN = 256
MAX_PAYLOAD_LEN = MAX_FRAME_LEN - MIN_FRAME_LEN
#: FLAGS values: 0 asks the receiver for an ACK, 1 suppresses it (honoured by A200 firmware:
#: UNCONFIRMED, so the driver always sends 0)
FLAG_ACK_REQUESTED = 0x00
FLAG_NO_ACK = 0x01

_HEADER = struct.Struct("<BBBBIBHB")


@dataclass(frozen=True, slots=True)
class HorizonFrame:
    """One validated frame. ``msg_type`` is the u16 TYPE; ``payload`` is still encoded."""

    msg_type: int
    payload: bytes = b""
    timestamp: int = 0
    flags: int = FLAG_ACK_REQUESTED
    version: int = 0

    @property
    def is_data(self) -> bool:
        """True for MCU data (``0x8000`` and above); anything below is a command, a request or
        an ACK."""
        return self.msg_type >= 0x8000

    def encode(self) -> bytes:
        return encode_frame(self.msg_type, self.payload, timestamp=self.timestamp, flags=self.flags,
                            version=self.version)


def encode_frame(msg_type: int, payload: bytes = b"", *, timestamp: int = 0, flags: int = FLAG_ACK_REQUESTED,
                 version: int = 0) -> bytes:
    """The wire bytes of one frame (spec §7.1). Raises ValueError for out-of-range fields."""
    if not 0 <= msg_type <= 0xFFFF:
        raise ValueError(f"msg_type must fit in u16, got {msg_type:#x}")
    if len(payload) > MAX_PAYLOAD_LEN:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_LEN}")
    if not 0 <= timestamp <= 0xFFFFFFFF:
        raise ValueError(f"timestamp must fit in u32, got {timestamp}")
    if not (0 <= flags <= 0xFF and 0 <= version <= 0xFF):
        raise ValueError(f"flags and version must fit in u8, got {flags}, {version}")
    length = HEADER_LEN - 3 + len(payload) + CRC_LEN
    body = _HEADER.pack(SOH, length, 0xFF - length, version, timestamp, flags, msg_type, STX) + bytes(payload)
    return body + crc16(body).to_bytes(2, "little")


def _check(frame: bytes | bytearray | memoryview) -> str | None:
    """Why ``frame`` (exactly one candidate, length already consistent) is invalid, or None."""
    if frame[11] != STX:
        return "bad_stx"
    if crc16(frame[:-CRC_LEN]) != (frame[-2] | frame[-1] << 8):
        return "bad_crc"
    return None


def _length_ok(length: int, length_comp: int) -> bool:
    return (length ^ length_comp) == 0xFF and MIN_FRAME_LEN <= length + 3 <= MAX_FRAME_LEN


def _unpack(frame: bytes) -> HorizonFrame:
    _, _, _, version, timestamp, flags, msg_type, _ = _HEADER.unpack_from(frame)
    return HorizonFrame(msg_type, frame[HEADER_LEN:-CRC_LEN], timestamp, flags, version)


def decode_frame(data: bytes) -> HorizonFrame:
    """Decode exactly one frame; raises :class:`ProtocolError` naming the failing byte offset."""
    if len(data) < MIN_FRAME_LEN:
        raise ProtocolError(f"frame of {len(data)} bytes is shorter than {MIN_FRAME_LEN}")
    if data[0] != SOH:
        raise ProtocolError(f"byte 0: expected SOH 0xAA, got {data[0]:#04x}")
    if not _length_ok(data[1], data[2]):
        raise ProtocolError(f"bytes 1-2: bad length pair {data[1]:#04x}/{data[2]:#04x}")
    if data[1] + 3 != len(data):
        raise ProtocolError(f"byte 1: LEN says {data[1] + 3} bytes, got {len(data)}")
    problem = _check(data)
    if problem == "bad_stx":
        raise ProtocolError(f"byte 11: expected STX 0x55, got {data[11]:#04x}")
    if problem == "bad_crc":
        raise ProtocolError(f"bytes {len(data) - 2}-{len(data) - 1}: CRC mismatch")
    return _unpack(bytes(data))


@dataclass
class ParserCounters:
    """What the parser saw. ``skipped_bytes`` counts bytes that were not part of a good frame
    (including bytes still pending at the end); the ``bad_*`` counters count rejected
    candidates, each of which cost one skipped byte."""

    frames: int = 0
    bytes_in: int = 0
    skipped_bytes: int = 0
    bad_length: int = 0
    bad_stx: int = 0
    bad_crc: int = 0

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in
                ("frames", "bytes_in", "skipped_bytes", "bad_length", "bad_stx", "bad_crc")}


@dataclass
class HorizonParser:
    """Push parser: ``feed(chunk) -> list[HorizonFrame]``. Keeps at most one partial frame."""

    counters: ParserCounters = field(default_factory=ParserCounters)
    _buffer: bytearray = field(default_factory=bytearray, repr=False)
    #: stream offset of ``_buffer[0]``
    _offset: int = field(default=0, repr=False)

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a candidate frame."""
        return len(self._buffer)

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[HorizonFrame]:
        return [frame for _, frame in self.feed_with_offsets(chunk)]

    def feed_with_offsets(self, chunk: bytes | bytearray | memoryview) -> list[tuple[int, HorizonFrame]]:
        """Like :meth:`feed`, each frame with the stream offset of its first byte."""
        self.counters.bytes_in += len(chunk)
        buf = self._buffer
        buf += chunk
        frames: list[tuple[int, HorizonFrame]] = []
        pos = 0
        end = len(buf)
        while True:
            start = buf.find(SOH, pos)
            if start < 0:
                self.counters.skipped_bytes += end - pos
                pos = end
                break
            self.counters.skipped_bytes += start - pos
            pos = start
            if end - pos < 3:
                break
            length = buf[pos + 1]
            if not _length_ok(length, buf[pos + 2]):
                self.counters.bad_length += 1
                self.counters.skipped_bytes += 1
                pos += 1
                continue
            total = length + 3
            if end - pos < total:
                break
            candidate = bytes(buf[pos:pos + total])
            problem = _check(candidate)
            if problem is not None:
                setattr(self.counters, problem, getattr(self.counters, problem) + 1)
                self.counters.skipped_bytes += 1
                pos += 1
                continue
            frames.append((self._offset + pos, _unpack(candidate)))
            self.counters.frames += 1
            pos += total
        del buf[:pos]
        self._offset += pos
        return frames

    def resync(self) -> list[HorizonFrame]:
        """Give up on the held candidate: drop its first byte and rescan what follows.

        A transport calls this when the line went quiet with bytes pending, so a noise header
        that claims a long frame cannot hold a real frame behind it until more data arrives.
        """
        return [frame for _, frame in self.resync_with_offsets()]

    def resync_with_offsets(self) -> list[tuple[int, HorizonFrame]]:
        if not self._buffer:
            return []
        rest = bytes(self._buffer[1:])
        self._buffer.clear()
        self._offset += 1
        self.counters.skipped_bytes += 1
        self.counters.bytes_in -= len(rest)  # feed() counts them again
        return self.feed_with_offsets(rest)

    def flush(self) -> int:
        """Discard a partial frame held at the end of a stream; returns the bytes dropped."""
        dropped = len(self._buffer)
        self.counters.skipped_bytes += dropped
        self._offset += dropped
        self._buffer.clear()
        return dropped
