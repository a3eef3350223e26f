"""The Horizon message set (spec §4–§5): which payload class a frame carries, and the one
import for all of them.

The payloads are frozen dataclasses with ``encode() -> bytes`` (the payload) and
``decode(payload)`` (raises :class:`~drivers.errors.ProtocolError` naming the byte offset):
host commands in :mod:`drivers.husky.horizon_commands` (with ``frame()``), what the MCU sends
in :mod:`drivers.husky.horizon_data`, codes and fixed point in
:mod:`drivers.husky.horizon_codes`. This module re-exports them all, so drivers, fakes and
tools import the protocol's vocabulary from one place.

Which code a message travels under: host commands and requests below ``0x8000``, MCU data at
``0x8000`` and above, ACKs are non-data frames from the MCU with a u16 result (spec §4.2).
:func:`decode_mcu_frame` turns any frame received from the MCU into one of these objects.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.husky.horizon import HorizonFrame
from drivers.husky.horizon_codes import (
    FREQ_ONESHOT,
    FREQ_UNSUBSCRIBE,
    REQUEST_OFFSET,
    AckResult,
    MessageType,
    SafetyFlag,
    from_fixed,
    message_name,
    to_fixed,
)
from drivers.husky.horizon_commands import DiffWheelSpeeds, MaxAccel, MaxSpeed, Request
from drivers.husky.horizon_data import (
    Ack,
    Echo,
    Encoders,
    FirmwareInfo,
    PlatformInfo,
    PlatformName,
    PowerSystem,
    SafetySystem,
    SystemStatus,
)

__all__ = [
    "FREQ_ONESHOT",
    "FREQ_UNSUBSCRIBE",
    "Ack",
    "AckResult",
    "DataMessage",
    "DiffWheelSpeeds",
    "Echo",
    "Encoders",
    "FirmwareInfo",
    "HostMessage",
    "MaxAccel",
    "MaxSpeed",
    "McuMessage",
    "MessageType",
    "PlatformInfo",
    "PlatformName",
    "PowerSystem",
    "Request",
    "SafetyFlag",
    "SafetySystem",
    "SystemStatus",
    "UnknownCommand",
    "UnknownData",
    "ack_frame",
    "data_frame",
    "decode_host_frame",
    "decode_mcu_frame",
    "from_fixed",
    "message_name",
    "to_fixed",
]


@dataclass(frozen=True, slots=True)
class UnknownData:
    """A data frame of a type this codec does not decode (kept raw)."""

    data_type: int
    payload: bytes


McuMessage = (Ack | Echo | Encoders | SafetySystem | SystemStatus | PowerSystem | PlatformInfo | PlatformName
              | FirmwareInfo | DiffWheelSpeeds | UnknownData)

_DATA_DECODERS: dict[int, type[Echo | Encoders | SafetySystem | SystemStatus | PowerSystem | PlatformInfo
                             | PlatformName | FirmwareInfo | DiffWheelSpeeds]] = {
    MessageType.DATA_ECHO: Echo,
    MessageType.DATA_PLATFORM_INFO: PlatformInfo,
    MessageType.DATA_PLATFORM_NAME: PlatformName,
    MessageType.DATA_FIRMWARE_INFO: FirmwareInfo,
    MessageType.DATA_SYSTEM_STATUS: SystemStatus,
    MessageType.DATA_POWER_SYSTEM: PowerSystem,
    MessageType.DATA_SAFETY_SYSTEM: SafetySystem,
    MessageType.DATA_DIFF_WHEEL_SPEEDS: DiffWheelSpeeds,
    MessageType.DATA_ENCODER: Encoders,
}


def decode_mcu_frame(frame: HorizonFrame) -> McuMessage:
    """Interpret a frame received from the MCU: non-data frames are ACKs (spec §4.2), data
    frames decode by type. Raises :class:`ProtocolError` for a malformed payload."""
    if not frame.is_data:
        return Ack.decode_frame(frame)
    decoder = _DATA_DECODERS.get(frame.msg_type)
    if decoder is None:
        return UnknownData(frame.msg_type, frame.payload)
    return decoder.decode(frame.payload)


@dataclass(frozen=True, slots=True)
class UnknownCommand:
    """A host frame of a type this codec does not decode (kept raw)."""

    msg_type: int
    payload: bytes


HostMessage = DiffWheelSpeeds | MaxSpeed | MaxAccel | Request | UnknownCommand

_SET_DECODERS: dict[int, type[DiffWheelSpeeds | MaxSpeed | MaxAccel]] = {
    MessageType.SET_DIFF_WHEEL_SPEEDS: DiffWheelSpeeds,
    MessageType.SET_MAX_SPEED: MaxSpeed,
    MessageType.SET_MAX_ACCEL: MaxAccel,
}


def decode_host_frame(frame: HorizonFrame) -> HostMessage:
    """Interpret a frame sent by the host (what a fake MCU or a TX capture sees). Raises
    :class:`ProtocolError` for a malformed payload of a known type."""
    if REQUEST_OFFSET <= frame.msg_type < 0x8000:
        return Request.decode_frame(frame)
    decoder = _SET_DECODERS.get(frame.msg_type)
    if decoder is None:
        return UnknownCommand(frame.msg_type, frame.payload)
    return decoder.decode(frame.payload)


DataMessage = Echo | Encoders | SafetySystem | SystemStatus | PowerSystem | PlatformInfo | PlatformName | FirmwareInfo


def data_frame(message: DataMessage | DiffWheelSpeeds, timestamp: int = 0) -> HorizonFrame:
    """The MCU-side frame carrying ``message`` (``0x8200`` for :class:`DiffWheelSpeeds`)."""
    return HorizonFrame(message.DATA_TYPE, message.encode(), timestamp=timestamp & 0xFFFFFFFF)


def ack_frame(acked: HorizonFrame, result: AckResult = AckResult.OK) -> HorizonFrame:
    """The ACK a well-behaved MCU returns: the acknowledged TYPE and TIMESTAMP echoed."""
    return HorizonFrame(acked.msg_type, int(result).to_bytes(2, "little"), timestamp=acked.timestamp)
