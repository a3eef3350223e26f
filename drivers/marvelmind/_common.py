"""Shared by the packet modules: type bytes, codes, names and the small unit helpers."""

from __future__ import annotations

from enum import IntEnum

from drivers.errors import ProtocolError

__all__ = [
    "KIND_STREAM",
    "KIND_USER",
    "PACKET_NAMES",
    "Code",
    "MalformedPacketError",
    "check_code",
    "device_time_s",
    "is_realtime",
    "to_ints",
]

#: packet type byte of streamed data, and of "device writes to user device" frames (0x02xx)
KIND_STREAM = 0x47
KIND_USER = 0x4A


class Code(IntEnum):
    """Packet codes of spec §3.0."""

    POSITION_CM = 0x0001
    POSITION_MM = 0x0011
    POSITION_RT = 0x0081
    BEACONS_CM = 0x0002
    BEACONS_MM = 0x0012
    RAW_IMU = 0x0003
    RAW_IMU_RT = 0x0083
    RAW_DISTANCES = 0x0004
    RAW_DISTANCES_RT = 0x0084
    FUSED_IMU = 0x0005
    FUSED_IMU_RT = 0x0085
    TELEMETRY = 0x0006
    QUALITY = 0x0007
    WAYPOINT = 0x0201
    ZONE = 0x0202
    USER_PAYLOAD = 0x0280


#: names used in logs and in ``huskyloc decode marvelmind`` output
PACKET_NAMES: dict[int, str] = {
    Code.POSITION_CM: "position_cm",
    Code.POSITION_MM: "position_mm",
    Code.POSITION_RT: "position_mm_realtime",
    Code.BEACONS_CM: "beacons_cm",
    Code.BEACONS_MM: "beacons_mm",
    Code.RAW_IMU: "raw_imu",
    Code.RAW_IMU_RT: "raw_imu_realtime",
    Code.RAW_DISTANCES: "raw_distances",
    Code.RAW_DISTANCES_RT: "raw_distances_realtime",
    Code.FUSED_IMU: "fused_imu",
    Code.FUSED_IMU_RT: "fused_imu_realtime",
    Code.TELEMETRY: "telemetry",
    Code.QUALITY: "quality",
    Code.WAYPOINT: "waypoint",
    Code.ZONE: "zone",
    Code.USER_PAYLOAD: "user_payload",
}

_REALTIME_CODES = frozenset({Code.POSITION_RT, Code.RAW_IMU_RT, Code.RAW_DISTANCES_RT, Code.FUSED_IMU_RT})


class MalformedPacketError(ProtocolError):
    """A frame with a good CRC whose payload does not fit its code's layout."""


def device_time_s(timestamp: int, *, ms: bool) -> float:
    return timestamp / 1000.0 if ms else timestamp / 64.0


def check_code(code: int, allowed: frozenset[int], cls: str) -> None:
    if code not in allowed:
        raise ValueError(f"{cls}: code 0x{code:04X} is not one of {sorted(f'0x{c:04X}' for c in allowed)}")


def to_ints(values: tuple[float, ...], per_lsb: float) -> tuple[int, ...]:
    return tuple(round(v / per_lsb) for v in values)



def is_realtime(code: int) -> bool:
    """True for the V7.200+ codes whose timestamp is 64-bit Unix milliseconds."""
    return code in _REALTIME_CODES
