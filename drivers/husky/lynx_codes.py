"""Lynx motor-controller codes (spec §9.3, LYNX ``can_api.hpp``): the API codes, the index
bytes of FEEDBACK and STATUS frames, the protection states with the host's speed cap in each,
and the 29-bit identifier ``ID = (api << 7) | node_id``. Pure constants and functions;
:mod:`drivers.husky.lynx` (the frame codec) re-exports them.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "MAX_NODE_ID",
    "PROTECTION_SPEED_CAP_RADPS",
    "FeedbackIndex",
    "LynxApi",
    "ProtectionState",
    "StatusIndex",
    "can_id",
    "protection_speed_cap_radps",
    "split_id",
]

MAX_NODE_ID = 0x7F
_MAX_API = (1 << 22) - 1  # 29-bit ID minus the 7 node bits


class LynxApi(IntEnum):
    """Message codes (spec §9.3, LYNX ``can_api.hpp``)."""

    VELOCITY_DEMAND = 0x606B
    FEEDBACK = 0x7000
    STATUS = 0x7001
    DEBUG = 0x7002
    FLUX_GAINS = 0x9000
    TORQUE_GAINS = 0x9001
    SPEED_GAINS = 0x9002
    FLUX_LIMITS = 0xA000
    TORQUE_LIMITS = 0xA001
    SPEED_LIMITS = 0xA002
    CALIBRATION_REQUEST = 0xB000
    CALIBRATION_ITERATION = 0xB001
    CALIBRATION_OFFSET = 0xB002
    CALIBRATION_CANCEL = 0xB003
    PROTECTION_SYSTEM_STATE = 0xC000
    PROTECTION_MOTOR_STATE = 0xC001
    BOOT_ALIVE = 0xF000
    BOOT_DATA = 0xF001
    BOOT_RESP = 0xF002
    BOOT_REQ = 0xF003


class FeedbackIndex(IntEnum):
    """First byte of a FEEDBACK frame. ``TRAVEL`` (rad) is UNCONFIRMED (newer LynxFeedback.msg)."""

    CURRENT_A = 0
    VOLTAGE_V = 1
    VELOCITY_RADPS = 2
    TRAVEL_RAD = 3


class StatusIndex(IntEnum):
    """First byte of a STATUS frame."""

    VERSION = 0
    MOTOR_TEMPERATURE = 1
    MCU_TEMPERATURE = 2
    PCB_TEMPERATURE = 3
    STATUS_FLAGS = 4
    WARNING_FLAGS = 5
    ERROR_FLAGS = 6


class ProtectionState(IntEnum):
    """Motor / system protection levels (LYNX-MSG); the system state is the maximum."""

    NORMAL = 0
    THROTTLED = 1
    OVERHEATED = 2
    ERROR = 3


#: The host's cap on every wheel demand (rad/s) in each *system* protection state, as
#: Clearpath's Lynx hardware interface applies it (LYNX-HW ``hardware.hpp``:
#: ``MAXIMUM_VELOCITY_THROTTLED_RADS`` 6.1535, ``MAXIMUM_VELOCITY_OVERHEATED_RADS`` 1.2307).
#: NORMAL has no cap beyond the platform's own speed limit (Clearpath's 12.307 rad/s is the
#: 2 m/s limit at r = 0.1625 m). ERROR gets the strictest cap: Clearpath leaves it uncapped,
#: but a driver in ERROR should not be driven fast even if the host's e-stop latch is released.
PROTECTION_SPEED_CAP_RADPS: dict[ProtectionState, float | None] = {
    ProtectionState.NORMAL: None,
    ProtectionState.THROTTLED: 6.1535,
    ProtectionState.OVERHEATED: 1.2307,
    ProtectionState.ERROR: 1.2307,
}


def protection_speed_cap_radps(state: ProtectionState) -> float | None:
    """The per-wheel demand cap (rad/s) in system protection ``state``; None: uncapped."""
    return PROTECTION_SPEED_CAP_RADPS[ProtectionState(state)]


def can_id(api: int, node_id: int) -> int:
    """The 29-bit arbitration ID of ``api`` addressed to / sent by ``node_id``."""
    if not 0 <= node_id <= MAX_NODE_ID:
        raise ValueError(f"node_id must be 0..{MAX_NODE_ID}, got {node_id}")
    if not 0 <= api <= _MAX_API:
        raise ValueError(f"api must fit 22 bits, got {api:#x}")
    return (api << 7) | node_id


def split_id(arbitration_id: int) -> tuple[int, int]:
    """``(api, node_id)`` of a 29-bit ID."""
    return (arbitration_id >> 7) & _MAX_API, arbitration_id & MAX_NODE_ID
