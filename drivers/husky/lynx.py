"""Pure codec for Clearpath Lynx motor-controller CAN frames (spec §9.3), no I/O.

``encode(frame) -> can.Message`` and ``decode(message) -> LynxFrame``. Every frame is 29-bit
extended with ``ID = (api << 7) | node_id``: bits 0–6 carry the node, bits 7–28 the API code.
Numbers are little-endian (IEEE-754 float32 for physical values; INFERRED from the host
driver copying host memory on x86/ARM).

Decoding policy:

- a frame that claims a known API but has the wrong length or an out-of-range value raises
  :class:`~drivers.errors.ProtocolError` (the driver counts and skips it);
- DLC 0 on a data API is a *request* (:class:`DataRequest`), which the host driver ignores;
- APIs the driver does not use (gains, limits, boot loader, unknown codes) decode to
  :class:`OtherFrame` with the raw bytes, so a busy bus never raises;
- standard (11-bit), remote, error and CAN-FD frames are not Lynx frames: ProtocolError.

Codes and identifiers are in :mod:`drivers.husky.lynx_codes` (re-exported here); the LAWICEL
text the A300's UDP bridge carries (spec §9.2) is :mod:`drivers.husky.slcan`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import can

from drivers.errors import ProtocolError
from drivers.husky.lynx_codes import (
    MAX_NODE_ID,
    PROTECTION_SPEED_CAP_RADPS,
    FeedbackIndex,
    LynxApi,
    ProtectionState,
    StatusIndex,
    can_id,
    protection_speed_cap_radps,
    split_id,
)

__all__ = [
    "MAX_NODE_ID",
    "PROTECTION_SPEED_CAP_RADPS",
    "CalibrationCancel",
    "CalibrationIteration",
    "CalibrationOffset",
    "CalibrationRequest",
    "DataRequest",
    "Debug",
    "Feedback",
    "FeedbackIndex",
    "FirmwareVersion",
    "LynxApi",
    "LynxFrame",
    "MotorProtection",
    "OtherFrame",
    "ProtectionState",
    "StatusFlags",
    "StatusIndex",
    "SystemProtection",
    "Temperature",
    "VelocityDemand",
    "can_id",
    "decode",
    "encode",
    "protection_speed_cap_radps",
    "split_id",
]

_TEMPERATURES = (StatusIndex.MOTOR_TEMPERATURE, StatusIndex.MCU_TEMPERATURE, StatusIndex.PCB_TEMPERATURE)
_FLAGS = (StatusIndex.STATUS_FLAGS, StatusIndex.WARNING_FLAGS, StatusIndex.ERROR_FLAGS)


# -- frames ------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class VelocityDemand:
    """Host -> driver: wheel angular velocity, already multiplied by the joint direction."""

    node_id: int
    velocity_radps: float


@dataclass(frozen=True, slots=True)
class Feedback:
    """Driver -> host: one measurement; ``index`` is a :class:`FeedbackIndex` value (any u8
    decodes, so a newer firmware's extra index is not an error)."""

    node_id: int
    index: int
    value: float


@dataclass(frozen=True, slots=True)
class FirmwareVersion:
    """STATUS index 0: ``major<<24 | minor<<16 | patch<<8 | build``; build != 0 = debug build."""

    node_id: int
    major: int
    minor: int
    patch: int
    build: int = 0

    @property
    def debug_build(self) -> bool:
        return self.build != 0


@dataclass(frozen=True, slots=True)
class Temperature:
    """STATUS index 1–3 (motor, MCU, PCB), °C."""

    node_id: int
    sensor: StatusIndex
    temperature_c: float


@dataclass(frozen=True, slots=True)
class StatusFlags:
    """STATUS index 4–6: status, warning or error flags (u32; bit meanings per firmware)."""

    node_id: int
    kind: StatusIndex
    flags: int


@dataclass(frozen=True, slots=True)
class Debug:
    """DEBUG: index 0–13 and four raw bytes (meaning per index; not used by the driver)."""

    node_id: int
    index: int
    data: bytes


@dataclass(frozen=True, slots=True)
class CalibrationRequest:
    node_id: int


@dataclass(frozen=True, slots=True)
class CalibrationCancel:
    node_id: int


@dataclass(frozen=True, slots=True)
class CalibrationIteration:
    node_id: int
    iteration: int


@dataclass(frozen=True, slots=True)
class CalibrationOffset:
    node_id: int
    offset: float


@dataclass(frozen=True, slots=True)
class SystemProtection:
    """Host -> driver: the maximum protection state over all drivers (sent 1 Hz and on change)."""

    node_id: int
    state: ProtectionState


@dataclass(frozen=True, slots=True)
class MotorProtection:
    """Driver -> host: this driver's own protection state."""

    node_id: int
    state: ProtectionState


@dataclass(frozen=True, slots=True)
class DataRequest:
    """A DLC-0 frame on a data API: a request, ignored by the host driver."""

    node_id: int
    api: int


@dataclass(frozen=True, slots=True)
class OtherFrame:
    """An extended frame whose API the driver does not use (gains, limits, boot, unknown)."""

    node_id: int
    api: int
    data: bytes


LynxFrame = (
    VelocityDemand | Feedback | FirmwareVersion | Temperature | StatusFlags | Debug
    | CalibrationRequest | CalibrationCancel | CalibrationIteration | CalibrationOffset
    | SystemProtection | MotorProtection | DataRequest | OtherFrame
)


# -- encoding ----------------------------------------------------------------------------------
def _f32(value: float, what: str) -> bytes:
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value}")
    try:
        return struct.pack("<f", value)
    except OverflowError as exc:
        raise ValueError(f"{what} does not fit float32: {value}") from exc


def _u32(value: int, what: str) -> bytes:
    if not 0 <= value <= 0xFFFFFFFF:
        raise ValueError(f"{what} must be a u32, got {value}")
    return struct.pack("<I", value)


def _u8(value: int, what: str) -> bytes:
    if not 0 <= value <= 0xFF:
        raise ValueError(f"{what} must be a u8, got {value}")
    return bytes((value,))


def _payload(frame: LynxFrame) -> tuple[int, bytes]:
    match frame:
        case VelocityDemand(velocity_radps=v):
            return LynxApi.VELOCITY_DEMAND, _f32(v, "velocity_radps")
        case Feedback(index=i, value=v):
            return LynxApi.FEEDBACK, _u8(i, "feedback index") + _f32(v, "feedback value")
        case FirmwareVersion(major=ma, minor=mi, patch=pa, build=bu):
            parts = [_u8(x, "version field")[0] for x in (ma, mi, pa, bu)]
            word = parts[0] << 24 | parts[1] << 16 | parts[2] << 8 | parts[3]
            return LynxApi.STATUS, bytes((StatusIndex.VERSION,)) + struct.pack("<I", word)
        case Temperature(sensor=s, temperature_c=t):
            if s not in _TEMPERATURES:
                raise ValueError(f"{s!r} is not a temperature index")
            return LynxApi.STATUS, bytes((s,)) + _f32(t, "temperature_c")
        case StatusFlags(kind=k, flags=f):
            if k not in _FLAGS:
                raise ValueError(f"{k!r} is not a flags index")
            return LynxApi.STATUS, bytes((k,)) + _u32(f, "flags")
        case Debug(index=i, data=d):
            if len(d) != 4:
                raise ValueError(f"debug data must be 4 bytes, got {len(d)}")
            return LynxApi.DEBUG, _u8(i, "debug index") + bytes(d)
        case CalibrationRequest():
            return LynxApi.CALIBRATION_REQUEST, b""
        case CalibrationCancel():
            return LynxApi.CALIBRATION_CANCEL, b""
        case CalibrationIteration(iteration=n):
            if not 0 <= n <= 0xFFFF:
                raise ValueError(f"iteration must be a u16, got {n}")
            return LynxApi.CALIBRATION_ITERATION, struct.pack("<H", n)
        case CalibrationOffset(offset=o):
            return LynxApi.CALIBRATION_OFFSET, _f32(o, "offset")
        case SystemProtection(state=s):
            return LynxApi.PROTECTION_SYSTEM_STATE, bytes((ProtectionState(s),))
        case MotorProtection(state=s):
            return LynxApi.PROTECTION_MOTOR_STATE, bytes((ProtectionState(s),))
        case DataRequest(api=a):
            return a, b""
        case OtherFrame(api=a, data=d):
            if len(d) > 8:
                raise ValueError(f"classic CAN carries at most 8 bytes, got {len(d)}")
            return a, bytes(d)
    raise TypeError(f"not a Lynx frame: {frame!r}")


def encode(frame: LynxFrame) -> can.Message:
    """The extended CAN frame for ``frame``; raises ValueError for values that do not fit."""
    api, data = _payload(frame)
    return can.Message(arbitration_id=can_id(api, frame.node_id), is_extended_id=True,
                       data=data, dlc=len(data))


# -- decoding ----------------------------------------------------------------------------------
def _expect(api: int, node_id: int, data: bytes, size: int) -> None:
    if len(data) != size:
        name = LynxApi(api).name if api in LynxApi._value2member_map_ else f"{api:#x}"
        raise ProtocolError(f"lynx {name} from node {node_id}: DLC {len(data)}, expected {size}")


def _protection(api: int, node_id: int, data: bytes) -> ProtectionState:
    _expect(api, node_id, data, 1)
    if data[0] not in ProtectionState._value2member_map_:
        raise ProtocolError(f"lynx protection state {data[0]} from node {node_id} is not 0..3")
    return ProtectionState(data[0])


def _decode_status(node_id: int, data: bytes) -> LynxFrame:
    _expect(LynxApi.STATUS, node_id, data, 5)
    index, body = data[0], data[1:]
    if index == StatusIndex.VERSION:
        (word,) = struct.unpack("<I", body)
        return FirmwareVersion(node_id, word >> 24, (word >> 16) & 0xFF, (word >> 8) & 0xFF, word & 0xFF)
    if index in _TEMPERATURES:
        return Temperature(node_id, StatusIndex(index), struct.unpack("<f", body)[0])
    if index in _FLAGS:
        return StatusFlags(node_id, StatusIndex(index), struct.unpack("<I", body)[0])
    raise ProtocolError(f"lynx STATUS from node {node_id}: unknown index {index}")


_DATA_APIS = frozenset({
    LynxApi.VELOCITY_DEMAND, LynxApi.FEEDBACK, LynxApi.STATUS, LynxApi.DEBUG,
    LynxApi.CALIBRATION_ITERATION, LynxApi.CALIBRATION_OFFSET,
    LynxApi.PROTECTION_SYSTEM_STATE, LynxApi.PROTECTION_MOTOR_STATE,
})


def _decode_known(api: int, node_id: int, data: bytes) -> LynxFrame | None:
    if api == LynxApi.VELOCITY_DEMAND:
        _expect(api, node_id, data, 4)
        return VelocityDemand(node_id, struct.unpack("<f", data)[0])
    if api == LynxApi.FEEDBACK:
        _expect(api, node_id, data, 5)
        return Feedback(node_id, data[0], struct.unpack("<f", data[1:])[0])
    if api == LynxApi.STATUS:
        return _decode_status(node_id, data)
    if api == LynxApi.DEBUG:
        _expect(api, node_id, data, 5)
        return Debug(node_id, data[0], bytes(data[1:]))
    if api == LynxApi.PROTECTION_SYSTEM_STATE:
        return SystemProtection(node_id, _protection(api, node_id, data))
    if api == LynxApi.PROTECTION_MOTOR_STATE:
        return MotorProtection(node_id, _protection(api, node_id, data))
    if api == LynxApi.CALIBRATION_ITERATION:
        _expect(api, node_id, data, 2)
        return CalibrationIteration(node_id, struct.unpack("<H", data)[0])
    if api == LynxApi.CALIBRATION_OFFSET:
        _expect(api, node_id, data, 4)
        return CalibrationOffset(node_id, struct.unpack("<f", data)[0])
    return None


def decode(message: can.Message) -> LynxFrame:
    """The Lynx frame carried by ``message``; raises :class:`ProtocolError` if it cannot be one."""
    if message.is_error_frame or message.is_remote_frame or message.is_fd or not message.is_extended_id:
        raise ProtocolError(f"not a Lynx frame (need a classic extended data frame): {message!r}")
    api, node_id = split_id(message.arbitration_id)
    data = bytes(message.data[: message.dlc])
    if api in (LynxApi.CALIBRATION_REQUEST, LynxApi.CALIBRATION_CANCEL):
        _expect(api, node_id, data, 0)
        return CalibrationRequest(node_id) if api == LynxApi.CALIBRATION_REQUEST else CalibrationCancel(node_id)
    if not data and api in _DATA_APIS:
        return DataRequest(node_id, api)
    frame = _decode_known(api, node_id, data)
    return frame if frame is not None else OtherFrame(node_id, api, data)
