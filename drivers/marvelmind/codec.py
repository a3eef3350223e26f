"""Marvelmind framing: a pure push decoder (bytes in, packets out, no I/O, no clock) and the
frame encoders (streamed frames for fakes, acknowledgements for the host).

The decoder follows spec §2.4: a buffer scan, not a byte-at-a-time state machine.

1. find the next 0xFF; bytes before it are noise;
2. check the header: type byte 0x47/0x4A and a plausible (code, N) pair, else drop one byte;
3. once 7 + N bytes are buffered, check the CRC: good -> decode and consume the frame;
   bad -> drop **one** byte and rescan, so a false header never swallows genuine frames;
4. guard (b): :meth:`MarvelmindCodec.stall` (the transport calls it when the line has been
   quiet for its stall limit) abandons the incomplete candidate, and any incomplete candidate
   after it, decoding every complete frame held behind it.

Every decision depends only on the bytes of the stream (and on where stalls happen), never on
how the stream was cut into chunks, so split delivery gives exactly the one-shot output (spec
§9.2). That is why the spec's guard (a) -- abandon an incomplete candidate as soon as a complete
frame with a good CRC shows up inside its claimed span -- is not used: a 0x0280 user payload may
carry a whole Marvelmind frame, and guard (a) would publish that inner frame and drop the
genuine outer one whenever a chunk boundary fell between the two ends (issue 11). The price: a
false header with a large N holds back the genuine frames in its span until the span fills
(at most 262 bytes) or the line stalls; nothing is lost.

A frame that is not inside an earlier candidate's span is decoded in the same
:meth:`~MarvelmindCodec.feed` call that delivers its last byte (the official Python reader
waits for the next byte, spec §8.2). The buffer holds at most one candidate's span (< 262
bytes) between calls and the work per call is bounded by slicing large chunks.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from drivers.marvelmind.crc import crc16_modbus
from drivers.marvelmind.packets import (
    KIND_STREAM,
    KIND_USER,
    Code,
    MalformedPacketError,
    Packet,
    UnknownPacket,
    decode_payload,
)

__all__ = [
    "MAX_FRAME_BYTES",
    "CodecCounters",
    "MarvelmindCodec",
    "decode_all",
    "encode",
    "encode_ack",
    "encode_frame",
    "encode_nak",
    "encode_user_data",
    "plausible_header",
]

HEADER_BYTES = 5
MAX_FRAME_BYTES = HEADER_BYTES + 255 + 2
_SLICE_BYTES = 4096
_NMEA_TAIL_BYTES = 100

#: smallest N of each fixed-layout code; longer payloads are accepted (extensions, §3.5)
_MIN_PAYLOAD: dict[int, int] = {  # keys are Code members, looked up by plain int
    Code.POSITION_CM: 16, Code.POSITION_MM: 22, Code.POSITION_RT: 26,
    Code.RAW_IMU: 32, Code.RAW_IMU_RT: 36, Code.RAW_DISTANCES: 32, Code.RAW_DISTANCES_RT: 36,
    Code.FUSED_IMU: 42, Code.FUSED_IMU_RT: 46, Code.TELEMETRY: 16, Code.QUALITY: 16,
    Code.WAYPOINT: 12, Code.ZONE: 37, Code.USER_PAYLOAD: 8,
}
_RECORD_BYTES: dict[int, int] = {Code.BEACONS_CM: 8, Code.BEACONS_MM: 14}
_NMEA_SENTENCE = re.compile(rb"\$([A-Z]{5},[\x20-\x29\x2b-\x7e]*)\*([0-9A-Fa-f]{2})\r?\n")


def plausible_header(kind: int, code: int, length: int) -> bool:
    """Spec §2.4 step 3. Unknown codes are let through in the ranges the device uses
    (0x00xx streamed, 0x02xx user frames) so that the CRC, not a whitelist, decides."""
    if kind == KIND_STREAM:
        if code > 0x00FF:
            return False
    elif kind == KIND_USER:
        if not 0x0200 <= code <= 0x02FF:
            return False
    else:
        return False
    record = _RECORD_BYTES.get(code)
    if record is not None:
        return length >= 1 and (length - 1) % record == 0
    return length >= _MIN_PAYLOAD.get(code, 0)


@dataclass
class CodecCounters:
    """What the decoder saw. ``noise_bytes`` counts every byte that was not part of an
    accepted frame (stray bytes, rejected headers, bytes of corrupted or abandoned frames)."""

    bytes_in: int = 0
    frames: dict[int, int] = field(default_factory=dict)
    unknown: dict[int, int] = field(default_factory=dict)
    crc_failures: int = 0
    header_rejects: int = 0
    malformed: int = 0
    abandoned: int = 0
    stalls: int = 0
    noise_bytes: int = 0
    nmea_sentences: int = 0

    @property
    def frames_total(self) -> int:
        return sum(self.frames.values())

    def as_dict(self) -> dict[str, Any]:
        """Plain data, codes as ``0x0011`` strings (for logs and the CLI summary)."""
        return {
            "bytes_in": self.bytes_in,
            "frames_total": self.frames_total,
            "frames": {f"0x{c:04X}": n for c, n in sorted(self.frames.items())},
            "unknown": {f"0x{c:04X}": n for c, n in sorted(self.unknown.items())},
            "crc_failures": self.crc_failures,
            "header_rejects": self.header_rejects,
            "malformed": self.malformed,
            "abandoned": self.abandoned,
            "stalls": self.stalls,
            "noise_bytes": self.noise_bytes,
            "nmea_sentences": self.nmea_sentences,
        }


class MarvelmindCodec:
    """Push decoder: ``codec.feed(chunk) -> list[Packet]``. Never raises on any input.

    :param emit_unknown: also return frames with a good CRC and an unknown code as
        :class:`UnknownPacket` (they are always counted in ``counters.unknown``).
    """

    def __init__(self, *, emit_unknown: bool = False):
        self.emit_unknown = emit_unknown
        self.counters = CodecCounters()
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self._nmea_tail = b""

    @property
    def pending_bytes(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Packet]:
        """Decode what ``chunk`` completes; returns the packets in stream order."""
        return [packet for _, packet in self.feed_with_offsets(chunk)]

    def feed_with_offsets(self, chunk: bytes | bytearray | memoryview) -> list[tuple[int, Packet]]:
        """As :meth:`feed`, each packet with the stream offset of its first byte."""
        out: list[tuple[int, Packet]] = []
        data = memoryview(chunk).cast("B")
        self.counters.bytes_in += len(data)
        for start in range(0, len(data), _SLICE_BYTES):
            self._buf += data[start:start + _SLICE_BYTES]
            self._scan(out)
        return out

    def stall(self) -> list[Packet]:
        """The line was quiet for the stall limit: abandon every incomplete candidate and return
        the complete frames that were held behind them, in stream order."""
        return [packet for _, packet in self.stall_with_offsets()]

    def stall_with_offsets(self) -> list[tuple[int, Packet]]:
        """As :meth:`stall`, each packet with the stream offset of its first byte."""
        out: list[tuple[int, Packet]] = []
        if self._buf:
            self.counters.stalls += 1
            self._scan(out, flush=True)
        self._nmea_tail = b""
        return out

    def reset(self) -> None:
        """Forget buffered bytes (the port was reopened); counters are kept."""
        if self._buf:
            self._drop(len(self._buf))
        self._nmea_tail = b""

    # -- scanning -----------------------------------------------------------------------------
    def _scan(self, out: list[tuple[int, Packet]], *, flush: bool = False) -> None:
        """Consume what the buffer decides. ``flush``: no more bytes are coming for now (a
        stall), so an incomplete candidate loses its first byte instead of waiting."""
        buf = self._buf
        n = len(buf)
        pos = 0
        while pos < n:
            i = buf.find(0xFF, pos)
            if i < 0:
                self._noise(pos, n)
                pos = n
                break
            if i > pos:
                self._noise(pos, i)
            pos = i
            avail = n - i
            if avail < HEADER_BYTES:
                if avail >= 2 and buf[i + 1] not in (KIND_STREAM, KIND_USER):
                    self.counters.header_rejects += 1
                elif flush:
                    self.counters.abandoned += 1
                else:
                    break  # wait for the rest of the header
                self._noise(i, i + 1)
                pos = i + 1
                continue
            if not plausible_header(buf[i + 1], buf[i + 2] | buf[i + 3] << 8, buf[i + 4]):
                self.counters.header_rejects += 1
                self._noise(i, i + 1)
                pos = i + 1
                continue
            end = i + HEADER_BYTES + buf[i + 4] + 2
            if end > n:
                if not flush:
                    break  # wait for the whole candidate, whatever its span already holds
                self.counters.abandoned += 1
                self._noise(i, i + 1)
                pos = i + 1
                continue
            frame = bytes(buf[i:end])
            if crc16_modbus(frame) != 0:
                self.counters.crc_failures += 1
                self._noise(i, i + 1)
                pos = i + 1
                continue
            self._accept(frame, self._offset + i, out)
            self._nmea_tail = b""
            pos = end
        del buf[:pos]
        self._offset += pos

    def _accept(self, frame: bytes, offset: int, out: list[tuple[int, Packet]]) -> None:
        kind, code = frame[1], frame[2] | frame[3] << 8
        payload = frame[HEADER_BYTES:-2]
        counters = self.counters
        try:
            packet = decode_payload(code, payload)
        except MalformedPacketError:
            counters.malformed += 1
            return
        if packet is None:
            counters.unknown[code] = counters.unknown.get(code, 0) + 1
            if self.emit_unknown:
                out.append((offset, UnknownPacket(kind, code, payload)))
            return
        counters.frames[code] = counters.frames.get(code, 0) + 1
        out.append((offset, packet))

    def _drop(self, count: int) -> None:
        self._noise(0, count)
        del self._buf[:count]
        self._offset += count

    def _noise(self, start: int, end: int) -> None:
        """Count dropped bytes and look for NMEA sentences in them (a port set to NMEA mode
        yields only text, spec §8.16)."""
        self.counters.noise_bytes += end - start
        span = self._buf[start:end]
        if 0xFF in span or (b"$" not in span and not self._nmea_tail):
            self._nmea_tail = b""
            return
        text = self._nmea_tail + bytes(span)
        last_end = 0
        for match in _NMEA_SENTENCE.finditer(text):
            if _nmea_checksum_ok(match.group(1), match.group(2)):
                self.counters.nmea_sentences += 1
            last_end = match.end()
        tail = text[last_end:]
        newline = tail.rfind(b"\n")
        if newline >= 0:
            tail = tail[newline + 1:]
        self._nmea_tail = tail[-_NMEA_TAIL_BYTES:]


def _nmea_checksum_ok(body: bytes, checksum: bytes) -> bool:
    value = 0
    for byte in body:
        value ^= byte
    return value == int(checksum, 16)


# -- encoders ----------------------------------------------------------------------------------
def _with_crc(body: bytes) -> bytes:
    return body + crc16_modbus(body).to_bytes(2, "little")


def encode_frame(kind: int, code: int, payload: bytes) -> bytes:
    """``FF kind code(LE) N payload CRC`` (spec §2.1)."""
    if len(payload) > 255:
        raise ValueError(f"payload of {len(payload)} bytes does not fit one frame (max 255)")
    return _with_crc(bytes([0xFF, kind, code & 0xFF, code >> 8, len(payload)]) + payload)


def encode(packet: Packet) -> bytes:
    """The complete frame a device would stream for ``packet``."""
    if isinstance(packet, UnknownPacket):
        return encode_frame(packet.kind, packet.code, packet.data)
    kind = KIND_USER if 0x0200 <= packet.code <= 0x02FF else KIND_STREAM
    return encode_frame(kind, packet.code, packet.payload())


def encode_ack(address: int, code: int) -> bytes:
    """Host -> hedgehog acknowledgement of a 0x4A frame: 6 bytes, e.g. ``07 4A 01 02 A0 D7``."""
    return _with_crc(bytes([address, KIND_USER, code & 0xFF, code >> 8]))


def encode_nak(address: int, code: int, error: int) -> bytes:
    """Host -> hedgehog refusal of a 0x4A frame (error 1 type, 2 code, 3 payload, 6 busy)."""
    return _with_crc(bytes([address, KIND_USER | 0x80, code & 0xFF, code >> 8, error]))


def encode_user_data(data: bytes) -> bytes:
    """Host -> hedgehog user data to relay (spec §4.2); the device buffer holds 128 bytes."""
    if len(data) > 128:
        raise ValueError(f"user data of {len(data)} bytes overruns the hedgehog's 128-byte buffer")
    return _with_crc(bytes([0x00, 0x49, 0x00, 0x02, len(data)]) + data)


def decode_all(chunks: Iterable[bytes], *, emit_unknown: bool = False) -> tuple[list[Packet], CodecCounters]:
    """Convenience for tests and tools: decode a whole capture."""
    codec = MarvelmindCodec(emit_unknown=emit_unknown)
    packets: list[Packet] = []
    for chunk in chunks:
        packets += codec.feed(chunk)
    return packets, codec.counters
