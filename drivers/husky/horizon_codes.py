"""Horizon type codes, result and flag bits, and fixed-point conversion (spec §4–§5).

Pure constants, fixed point and the payload length check every message decoder makes;
:mod:`drivers.husky.horizon_messages` re-exports them.
"""

from __future__ import annotations

import math
from enum import IntEnum, IntFlag

from drivers.errors import ProtocolError

__all__ = [
    "FIXED_RANGES",
    "FREQ_ONESHOT",
    "FREQ_UNSUBSCRIBE",
    "REQUEST_OFFSET",
    "AckResult",
    "MessageType",
    "SafetyFlag",
    "check_length",
    "from_fixed",
    "message_name",
    "to_fixed",
]

REQUEST_OFFSET = 0x4000
FREQ_ONESHOT = 0
FREQ_UNSUBSCRIBE = 0xFFFF


class MessageType(IntEnum):
    """Type codes a Husky driver uses or may meet (spec §5.1)."""

    SET_PLATFORM_NAME = 0x0002
    SET_PLATFORM_TIME = 0x0005
    SET_SAFETY_SYSTEM = 0x0010
    SET_DIFF_WHEEL_SPEEDS = 0x0200
    SET_DIFF_CTRL_CONSTS = 0x0201
    SET_DIFF_WHEEL_SETPTS = 0x0202
    SET_ACKERMANN_SETPT = 0x0203
    SET_VELOCITY_SETPT = 0x0204
    SET_TURN_SETPT = 0x0205
    SET_MAX_SPEED = 0x0210
    SET_MAX_ACCEL = 0x0211
    CMD_PROCESSOR_RESET = 0x2000
    CMD_RESTORE_SETTINGS = 0x2001
    CMD_STORE_SETTINGS = 0x2002
    REQUEST_ECHO = 0x4000
    REQUEST_PLATFORM_INFO = 0x4001
    REQUEST_PLATFORM_NAME = 0x4002
    REQUEST_FIRMWARE_INFO = 0x4003
    REQUEST_SYSTEM_STATUS = 0x4004
    REQUEST_POWER_SYSTEM = 0x4005
    REQUEST_SAFETY_SYSTEM = 0x4010
    REQUEST_DIFF_WHEEL_SPEEDS = 0x4200
    REQUEST_MAX_SPEED = 0x4210
    REQUEST_MAX_ACCEL = 0x4211
    REQUEST_ENCODER = 0x4800
    REQUEST_ENCODER_RAW = 0x4801
    DATA_ECHO = 0x8000
    DATA_PLATFORM_INFO = 0x8001
    DATA_PLATFORM_NAME = 0x8002
    DATA_FIRMWARE_INFO = 0x8003
    DATA_SYSTEM_STATUS = 0x8004
    DATA_POWER_SYSTEM = 0x8005
    DATA_SAFETY_SYSTEM = 0x8010
    DATA_DIFF_WHEEL_SPEEDS = 0x8200
    DATA_MAX_SPEED = 0x8210
    DATA_MAX_ACCEL = 0x8211
    DATA_ENCODER = 0x8800
    DATA_ENCODER_RAW = 0x8801


def message_name(msg_type: int) -> str:
    """The spec's name of a type code, or ``UNKNOWN_0x....``."""
    try:
        return MessageType(msg_type).name
    except ValueError:
        return f"UNKNOWN_{msg_type:#06x}"


class AckResult(IntFlag):
    """ACK result bits; 0 is success (spec §4.2)."""

    OK = 0
    BAD_CHECKSUM = 0x0001
    BAD_TYPE = 0x0002
    BAD_FORMAT = 0x0004
    OUT_OF_RANGE = 0x0008
    NO_BANDWIDTH = 0x0010
    FREQUENCY_TOO_HIGH = 0x0020
    TOO_MANY_SUBSCRIPTIONS = 0x0040


class SafetyFlag(IntFlag):
    """DATA_SAFETY_SYSTEM bits, Husky mapping (spec §5.2.3)."""

    NONE = 0
    TIMEOUT = 0x0001
    LOCKOUT = 0x0002
    ESTOP = 0x0008
    CCI = 0x0010
    NO_BATTERY = 0x0020
    CURRENT_LIMIT = 0x0040


FIXED_RANGES = {16: (-(1 << 15), (1 << 15) - 1), 32: (-(1 << 31), (1 << 31) - 1)}


def to_fixed(value: float, scale: float, bits: int = 16) -> int:
    """``int(value * scale)`` truncated toward zero (as the reference), clamped to a signed
    ``bits``-wide integer; +/-inf saturate. Raises ValueError for NaN."""
    low, high = FIXED_RANGES[bits]
    scaled = value * scale
    if math.isnan(scaled):
        raise ValueError("cannot encode NaN as fixed point")
    if scaled >= high:
        return high
    if scaled <= low:
        return low
    return int(scaled)


def from_fixed(raw: int, scale: float) -> float:
    return raw / scale


def check_length(payload: bytes, length: int, what: str) -> None:
    """:class:`~drivers.errors.ProtocolError` unless ``payload`` is exactly ``length`` bytes."""
    if len(payload) != length:
        raise ProtocolError(f"{what}: payload must be {length} bytes, got {len(payload)}")
