"""Horizon payloads the MCU sends (spec §4.2, §5.2): the ACK and the ``0x8000``-range data
messages (``0x8200`` wheel speeds excepted: :class:`~drivers.husky.horizon_commands.DiffWheelSpeeds`
is both a command and its data). Frozen dataclasses, pure ``encode()`` / ``decode(payload)``;
decoding raises :class:`~drivers.errors.ProtocolError` naming the byte offset. Which class a
received frame becomes is :func:`drivers.husky.horizon_messages.decode_mcu_frame`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar, Self

from drivers.errors import ProtocolError
from drivers.husky.horizon import HorizonFrame
from drivers.husky.horizon_codes import (
    FIXED_RANGES,
    AckResult,
    MessageType,
    SafetyFlag,
    check_length,
    from_fixed,
    to_fixed,
)

__all__ = [
    "Ack",
    "Echo",
    "Encoders",
    "FirmwareInfo",
    "PlatformInfo",
    "PlatformName",
    "PowerSystem",
    "SafetySystem",
    "SystemStatus",
]


@dataclass(frozen=True, slots=True)
class Ack:
    """An acknowledgement: ``acked_type`` is the TYPE the MCU echoed, ``result`` the bits."""

    acked_type: int
    result: AckResult = AckResult.OK

    @property
    def ok(self) -> bool:
        return self.result == AckResult.OK

    def encode(self) -> bytes:
        return int(self.result).to_bytes(2, "little")

    @classmethod
    def decode_frame(cls, frame: HorizonFrame) -> Self:
        check_length(frame.payload, 2, "ACK")
        return cls(frame.msg_type, AckResult(int.from_bytes(frame.payload, "little")))


@dataclass(frozen=True, slots=True)
class Echo:
    """``0x8000`` DATA_ECHO: empty."""

    DATA_TYPE: ClassVar[int] = MessageType.DATA_ECHO

    def encode(self) -> bytes:
        return b""

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        check_length(payload, 0, "DATA_ECHO")
        return cls()


@dataclass(frozen=True, slots=True)
class Encoders:
    """``0x8800`` DATA_ENCODER: cumulative travel (mm, i32, wraps) and speed (mm/s) per
    encoder; index 0 is left, 1 right on the A200 (spec §5.2.2)."""

    travel_mm: tuple[int, ...]
    speed_mmps: tuple[int, ...]

    DATA_TYPE: ClassVar[int] = MessageType.DATA_ENCODER

    def __post_init__(self) -> None:
        if len(self.travel_mm) != len(self.speed_mmps) or len(self.travel_mm) > 255:
            raise ValueError("travel_mm and speed_mmps must have the same length (<= 255)")

    @classmethod
    def from_si(cls, travel_m: tuple[float, ...], speed_mps: tuple[float, ...]) -> Self:
        return cls(tuple(to_fixed(t, 1000.0, 32) for t in travel_m), tuple(to_fixed(s, 1000.0) for s in speed_mps))

    @property
    def travel_m(self) -> tuple[float, ...]:
        return tuple(from_fixed(t, 1000.0) for t in self.travel_mm)

    @property
    def speed_mps(self) -> tuple[float, ...]:
        return tuple(from_fixed(s, 1000.0) for s in self.speed_mmps)

    def encode(self) -> bytes:
        n = len(self.travel_mm)
        clamp32 = (max(FIXED_RANGES[32][0], min(FIXED_RANGES[32][1], t)) for t in self.travel_mm)
        clamp16 = (max(FIXED_RANGES[16][0], min(FIXED_RANGES[16][1], s)) for s in self.speed_mmps)
        return struct.pack(f"<B{n}i{n}h", n, *clamp32, *clamp16)

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        if not payload:
            raise ProtocolError("DATA_ENCODER: empty payload")
        n = payload[0]
        check_length(payload, 1 + 6 * n, f"DATA_ENCODER with n={n}")
        values = struct.unpack_from(f"<{n}i{n}h", payload, 1)
        return cls(tuple(values[:n]), tuple(values[n:]))


@dataclass(frozen=True, slots=True)
class SafetySystem:
    """``0x8010`` DATA_SAFETY_SYSTEM: the u16 flag word (:class:`SafetyFlag`)."""

    flags: int

    DATA_TYPE: ClassVar[int] = MessageType.DATA_SAFETY_SYSTEM

    def has(self, flag: SafetyFlag) -> bool:
        return bool(self.flags & flag)

    @property
    def named(self) -> dict[str, bool]:
        """Every known flag by lower-case name (``estop``, ``lockout``, ...)."""
        return {str(f.name).lower(): self.has(f) for f in SafetyFlag if f.value}

    def encode(self) -> bytes:
        return (self.flags & 0xFFFF).to_bytes(2, "little")

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        check_length(payload, 2, "DATA_SAFETY_SYSTEM")
        return cls(int.from_bytes(payload, "little"))


def _pack_i16_list(values: tuple[float, ...], scale: float) -> bytes:
    return struct.pack(f"<B{len(values)}h", len(values), *(to_fixed(v, scale) for v in values))


def _unpack_i16_list(payload: bytes, offset: int, scale: float, what: str) -> tuple[tuple[float, ...], int]:
    if offset >= len(payload):
        raise ProtocolError(f"{what}: byte {offset}: missing count")
    n = payload[offset]
    end = offset + 1 + 2 * n
    if end > len(payload):
        raise ProtocolError(f"{what}: byte {offset}: count {n} runs past the {len(payload)}-byte payload")
    values = struct.unpack_from(f"<{n}h", payload, offset + 1)
    return tuple(from_fixed(v, scale) for v in values), end


@dataclass(frozen=True, slots=True)
class SystemStatus:
    """``0x8004`` DATA_SYSTEM_STATUS. Husky indices (spec §5.2.4): voltages = battery, left
    driver, right driver; currents = MCU/user, left, right; temperatures = left driver, right
    driver, left motor, right motor."""

    uptime_ms: int
    voltages_v: tuple[float, ...]
    currents_a: tuple[float, ...]
    temperatures_c: tuple[float, ...]

    DATA_TYPE: ClassVar[int] = MessageType.DATA_SYSTEM_STATUS

    def encode(self) -> bytes:
        return (struct.pack("<I", self.uptime_ms & 0xFFFFFFFF) + _pack_i16_list(self.voltages_v, 100.0)
                + _pack_i16_list(self.currents_a, 100.0) + _pack_i16_list(self.temperatures_c, 100.0))

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        what = "DATA_SYSTEM_STATUS"
        if len(payload) < 7:
            raise ProtocolError(f"{what}: payload of {len(payload)} bytes is shorter than 7")
        (uptime_ms,) = struct.unpack_from("<I", payload)
        voltages, offset = _unpack_i16_list(payload, 4, 100.0, what)
        currents, offset = _unpack_i16_list(payload, offset, 100.0, what)
        temperatures, offset = _unpack_i16_list(payload, offset, 100.0, what)
        if offset != len(payload):
            raise ProtocolError(f"{what}: byte {offset}: {len(payload) - offset} trailing bytes")
        return cls(uptime_ms, voltages, currents, temperatures)


@dataclass(frozen=True, slots=True)
class PowerSystem:
    """``0x8005`` DATA_POWER_SYSTEM per battery: charge (x100; fraction or percent is
    UNCONFIRMED), capacity (Wh, unscaled) and a description byte (bit 7 present, bit 6 in use,
    bits 0-3 type)."""

    charges: tuple[float, ...]
    capacities_wh: tuple[int, ...]
    descriptions: tuple[int, ...]

    DATA_TYPE: ClassVar[int] = MessageType.DATA_POWER_SYSTEM

    def __post_init__(self) -> None:
        if not len(self.charges) == len(self.capacities_wh) == len(self.descriptions):
            raise ValueError("charges, capacities_wh and descriptions must have the same length")

    def present(self, index: int) -> bool:
        return bool(self.descriptions[index] & 0x80)

    def encode(self) -> bytes:
        n = len(self.charges)
        capacities = (max(-32768, min(32767, c)) for c in self.capacities_wh)
        return struct.pack(f"<B{n}h{n}h{n}B", n, *(to_fixed(c, 100.0) for c in self.charges), *capacities,
                           *(d & 0xFF for d in self.descriptions))

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        if not payload:
            raise ProtocolError("DATA_POWER_SYSTEM: empty payload")
        n = payload[0]
        check_length(payload, 1 + 5 * n, f"DATA_POWER_SYSTEM with n={n}")
        values = struct.unpack_from(f"<{n}h{n}h{n}B", payload, 1)
        return cls(tuple(from_fixed(v, 100.0) for v in values[:n]), tuple(values[n:2 * n]), tuple(values[2 * n:]))


@dataclass(frozen=True, slots=True)
class PlatformInfo:
    """``0x8001`` DATA_PLATFORM_INFO: model string, revision, serial number."""

    model: str
    revision: int
    serial: int

    DATA_TYPE: ClassVar[int] = MessageType.DATA_PLATFORM_INFO

    def encode(self) -> bytes:
        model = self.model.encode("ascii", "replace")[:255]
        return bytes([len(model)]) + model + struct.pack("<BI", self.revision & 0xFF, self.serial & 0xFFFFFFFF)

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        if not payload:
            raise ProtocolError("DATA_PLATFORM_INFO: empty payload")
        m = payload[0]
        check_length(payload, m + 6, f"DATA_PLATFORM_INFO with model length {m}")
        revision, serial = struct.unpack_from("<BI", payload, 1 + m)
        return cls(payload[1:1 + m].decode("ascii", "replace"), revision, serial)


@dataclass(frozen=True, slots=True)
class PlatformName:
    """``0x8002`` DATA_PLATFORM_NAME: u8 length + ASCII."""

    name: str

    DATA_TYPE: ClassVar[int] = MessageType.DATA_PLATFORM_NAME

    def encode(self) -> bytes:
        name = self.name.encode("ascii", "replace")[:255]
        return bytes([len(name)]) + name

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        if not payload:
            raise ProtocolError("DATA_PLATFORM_NAME: empty payload")
        check_length(payload, payload[0] + 1, f"DATA_PLATFORM_NAME with length {payload[0]}")
        return cls(payload[1:].decode("ascii", "replace"))


@dataclass(frozen=True, slots=True)
class FirmwareInfo:
    """``0x8003`` DATA_FIRMWARE_INFO. ``build_time`` is the packed field; the year field's
    epoch (offset from 2000?) is UNCONFIRMED, so it is reported raw."""

    firmware_major: int
    firmware_minor: int
    protocol_major: int
    protocol_minor: int
    build_time: int

    DATA_TYPE: ClassVar[int] = MessageType.DATA_FIRMWARE_INFO

    @property
    def build_fields(self) -> dict[str, int]:
        t = self.build_time
        return {"year": (t >> 21) & 0x7F, "month": (t >> 17) & 0xF, "day": (t >> 11) & 0x3F,
                "hour": (t >> 6) & 0x1F, "minute": t & 0x3F}

    def encode(self) -> bytes:
        return struct.pack("<4BI", self.firmware_major & 0xFF, self.firmware_minor & 0xFF,
                           self.protocol_major & 0xFF, self.protocol_minor & 0xFF, self.build_time & 0xFFFFFFFF)

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        check_length(payload, 8, "DATA_FIRMWARE_INFO")
        return cls(*struct.unpack("<4BI", payload))
