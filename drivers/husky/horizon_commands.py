"""Horizon payloads the host sends (spec §5.1–§5.2): wheel speeds, speed and acceleration
limits, and data requests. Frozen dataclasses with pure ``encode()`` / ``decode(payload)`` and
``frame()``, the ACK-requesting frame that carries them. Physical values are floats in SI
units; fixed point follows the reference (scale, truncate toward zero) and **clamps to the
field's range before packing**, so an out-of-range value saturates instead of wrapping (spec
§5.2). Which class a host frame becomes is :func:`drivers.husky.horizon_messages.decode_host_frame`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar, Self

from drivers.husky.horizon import FLAG_ACK_REQUESTED, HorizonFrame
from drivers.husky.horizon_codes import FREQ_ONESHOT, REQUEST_OFFSET, MessageType, check_length, from_fixed, to_fixed

__all__ = ["DiffWheelSpeeds", "MaxAccel", "MaxSpeed", "Request"]


def _host_frame(msg_type: int, payload: bytes, timestamp: int) -> HorizonFrame:
    return HorizonFrame(msg_type, payload, timestamp=timestamp, flags=FLAG_ACK_REQUESTED)


@dataclass(frozen=True, slots=True)
class DiffWheelSpeeds:
    """``0x0200`` command / ``0x8200`` data: side speeds (m/s) and ramp rates (m/s²), x100."""

    left_mps: float
    right_mps: float
    left_accel_mps2: float = 0.0
    right_accel_mps2: float = 0.0

    SET_TYPE: ClassVar[int] = MessageType.SET_DIFF_WHEEL_SPEEDS
    DATA_TYPE: ClassVar[int] = MessageType.DATA_DIFF_WHEEL_SPEEDS
    _FMT: ClassVar[struct.Struct] = struct.Struct("<4h")

    def encode(self) -> bytes:
        values = (self.left_mps, self.right_mps, self.left_accel_mps2, self.right_accel_mps2)
        return self._FMT.pack(*(to_fixed(v, 100.0) for v in values))

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        check_length(payload, cls._FMT.size, "DIFF_WHEEL_SPEEDS")
        return cls(*(from_fixed(v, 100.0) for v in cls._FMT.unpack(payload)))

    def frame(self, timestamp: int = 0) -> HorizonFrame:
        return _host_frame(self.SET_TYPE, self.encode(), timestamp)


@dataclass(frozen=True, slots=True)
class _ForwardReverse:
    forward: float
    reverse: float

    SET_TYPE: ClassVar[int] = 0
    _FMT: ClassVar[struct.Struct] = struct.Struct("<2h")

    def encode(self) -> bytes:
        return self._FMT.pack(to_fixed(self.forward, 100.0), to_fixed(self.reverse, 100.0))

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        check_length(payload, cls._FMT.size, cls.__name__)
        forward, reverse = cls._FMT.unpack(payload)
        return cls(from_fixed(forward, 100.0), from_fixed(reverse, 100.0))

    def frame(self, timestamp: int = 0) -> HorizonFrame:
        return _host_frame(self.SET_TYPE, self.encode(), timestamp)


@dataclass(frozen=True, slots=True)
class MaxSpeed(_ForwardReverse):
    """``0x0210`` SET_MAX_SPEED: forward and reverse limits in m/s (x100)."""

    SET_TYPE: ClassVar[int] = MessageType.SET_MAX_SPEED


@dataclass(frozen=True, slots=True)
class MaxAccel(_ForwardReverse):
    """``0x0211`` SET_MAX_ACCEL: forward and reverse limits in m/s² (x100)."""

    SET_TYPE: ClassVar[int] = MessageType.SET_MAX_ACCEL


@dataclass(frozen=True, slots=True)
class Request:
    """A request for ``data_type`` (a ``0x8000``-range code): one-shot (``frequency_hz=0``),
    subscribe at 1..0xFFFE Hz, or unsubscribe (``0xFFFF``). Sent under ``data_type - 0x4000``."""

    data_type: int
    frequency_hz: int = FREQ_ONESHOT

    def __post_init__(self) -> None:
        if not 0x8000 <= self.data_type <= 0xBFFF:
            raise ValueError(f"data_type must be a data code (0x8000-0xBFFF), got {self.data_type:#06x}")
        if not 0 <= self.frequency_hz <= 0xFFFF:
            raise ValueError(f"frequency_hz must fit in u16, got {self.frequency_hz}")

    @property
    def msg_type(self) -> int:
        return self.data_type - REQUEST_OFFSET

    def encode(self) -> bytes:
        return self.frequency_hz.to_bytes(2, "little")

    @classmethod
    def decode_frame(cls, frame: HorizonFrame) -> Self:
        check_length(frame.payload, 2, "REQUEST")
        return cls(frame.msg_type + REQUEST_OFFSET, int.from_bytes(frame.payload, "little"))

    def frame(self, timestamp: int = 0) -> HorizonFrame:
        return _host_frame(self.msg_type, self.encode(), timestamp)
