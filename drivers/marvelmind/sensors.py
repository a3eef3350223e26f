"""Raw IMU, raw distances and fused IMU packets (spec §3.7–3.9). Parts the device flags as
"not available" decode to ``None``, never to zeros that look like data."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import ClassVar

from drivers.marvelmind._common import Code, check_code, to_ints

__all__ = ["DistanceItem", "FusedImu", "RawDistances", "RawImu"]

_ACCEL_MPS2_PER_LSB = 9.80665e-3  # 1 mg
_GYRO_RADPS_PER_LSB = math.radians(0.0175)
_COMPASS_LSB_PER_GAUSS_XY = 1100.0
_COMPASS_LSB_PER_GAUSS_Z = 980.0
_QUATERNION_SCALE = 10000.0

# -- raw IMU -----------------------------------------------------------------------------------
_IMU_HEAD = struct.Struct("<9hB5x")
_IMU_TAIL32 = struct.Struct("<IB3x")
_IMU_TAIL64 = struct.Struct("<qB3x")


@dataclass(frozen=True, slots=True)
class RawImu:
    """Raw inertial sensors, codes 0x0003 (32-bit time) and 0x0083 (real-time)."""

    code: int
    address: int
    accel_mps2: tuple[float, float, float] | None
    gyro_radps: tuple[float, float, float] | None
    compass_gauss: tuple[float, float, float] | None
    timestamp: int
    flags: int

    CODES: ClassVar[frozenset[int]] = frozenset({Code.RAW_IMU, Code.RAW_IMU_RT})

    @property
    def t_device_s(self) -> float:
        return self.timestamp / 1000.0

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> RawImu:
        *raw, address = _IMU_HEAD.unpack_from(payload)
        tail = _IMU_TAIL64 if code == Code.RAW_IMU_RT else _IMU_TAIL32
        ts, flags = tail.unpack_from(payload, _IMU_HEAD.size)
        accel = None if flags & 0x01 else tuple(v * _ACCEL_MPS2_PER_LSB for v in raw[0:3])
        gyro = None if flags & 0x02 else tuple(v * _GYRO_RADPS_PER_LSB for v in raw[3:6])
        compass = None if flags & 0x04 else (raw[6] / _COMPASS_LSB_PER_GAUSS_XY,
                                             raw[7] / _COMPASS_LSB_PER_GAUSS_XY,
                                             raw[8] / _COMPASS_LSB_PER_GAUSS_Z)
        return cls(code, address, accel, gyro, compass, ts, flags)

    def payload(self) -> bytes:
        check_code(self.code, self.CODES, "RawImu")
        accel = to_ints(self.accel_mps2, _ACCEL_MPS2_PER_LSB) if self.accel_mps2 else (0, 0, 0)
        gyro = to_ints(self.gyro_radps, _GYRO_RADPS_PER_LSB) if self.gyro_radps else (0, 0, 0)
        compass = (0, 0, 0)
        if self.compass_gauss is not None:
            cx, cy, cz = self.compass_gauss
            compass = (round(cx * _COMPASS_LSB_PER_GAUSS_XY), round(cy * _COMPASS_LSB_PER_GAUSS_XY),
                       round(cz * _COMPASS_LSB_PER_GAUSS_Z))
        tail = _IMU_TAIL64 if self.code == Code.RAW_IMU_RT else _IMU_TAIL32
        return _IMU_HEAD.pack(*accel, *gyro, *compass, self.address) + tail.pack(self.timestamp, self.flags)


# -- raw distances -----------------------------------------------------------------------------
_DIST_ITEM = struct.Struct("<BIB")
_DIST_TAIL32 = struct.Struct("<IHx")
_DIST_TAIL64 = struct.Struct("<qHx")


@dataclass(frozen=True, slots=True)
class DistanceItem:
    beacon_address: int
    distance_m: float
    flags: int = 0

    @property
    def valid(self) -> bool:
        """False for an empty item (address 0) or a distance flagged not applicable."""
        return self.beacon_address != 0 and not self.flags & 0x01


@dataclass(frozen=True, slots=True)
class RawDistances:
    """Raw distances hedgehog -> beacons, codes 0x0004 and 0x0084; always four items."""

    code: int
    address: int
    items: tuple[DistanceItem, DistanceItem, DistanceItem, DistanceItem]
    timestamp: int
    latency_ms: int

    CODES: ClassVar[frozenset[int]] = frozenset({Code.RAW_DISTANCES, Code.RAW_DISTANCES_RT})

    @property
    def distances_m(self) -> dict[int, float]:
        """Valid distances by beacon address (associate by address, never by item index)."""
        return {item.beacon_address: item.distance_m for item in self.items if item.valid}

    @property
    def t_device_s(self) -> float:
        return self.timestamp / 1000.0

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> RawDistances:
        items = []
        for i in range(4):
            beacon, distance_mm, flags = _DIST_ITEM.unpack_from(payload, 1 + i * _DIST_ITEM.size)
            items.append(DistanceItem(beacon, distance_mm / 1000.0, flags))
        tail = _DIST_TAIL64 if code == Code.RAW_DISTANCES_RT else _DIST_TAIL32
        ts, latency = tail.unpack_from(payload, 1 + 4 * _DIST_ITEM.size)
        return cls(code, payload[0], (items[0], items[1], items[2], items[3]), ts, latency)

    def payload(self) -> bytes:
        check_code(self.code, self.CODES, "RawDistances")
        body = bytearray([self.address])
        for item in self.items:
            body += _DIST_ITEM.pack(item.beacon_address, round(item.distance_m * 1000.0), item.flags)
        tail = _DIST_TAIL64 if self.code == Code.RAW_DISTANCES_RT else _DIST_TAIL32
        return bytes(body + tail.pack(self.timestamp, self.latency_ms))


# -- fused IMU ---------------------------------------------------------------------------------
_FUSED_HEAD = struct.Struct("<3i4h3h3hBx")
_FUSED_TAIL32 = struct.Struct("<IB3x")
_FUSED_TAIL64 = struct.Struct("<qB3x")


@dataclass(frozen=True, slots=True)
class FusedImu:
    """Processed (sensor fusion) IMU output, codes 0x0005 and 0x0085."""

    code: int
    address: int
    position_m: tuple[float, float, float] | None
    quaternion_wxyz: tuple[float, float, float, float] | None
    velocity_mps: tuple[float, float, float] | None
    acceleration_mps2: tuple[float, float, float] | None
    timestamp: int
    flags: int

    CODES: ClassVar[frozenset[int]] = frozenset({Code.FUSED_IMU, Code.FUSED_IMU_RT})

    @property
    def t_device_s(self) -> float:
        return self.timestamp / 1000.0

    @property
    def yaw_rad(self) -> float | None:
        """Rotation about z from the quaternion, in (-pi, pi]; ``None`` when n/a."""
        if self.quaternion_wxyz is None:
            return None
        w, x, y, z = self.quaternion_wxyz
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> FusedImu:
        v = _FUSED_HEAD.unpack_from(payload)
        tail = _FUSED_TAIL64 if code == Code.FUSED_IMU_RT else _FUSED_TAIL32
        ts, flags = tail.unpack_from(payload, _FUSED_HEAD.size)
        pos = None if flags & 0x01 else (v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0)
        quat = None if flags & 0x02 else tuple(q / _QUATERNION_SCALE for q in v[3:7])
        vel = None if flags & 0x04 else tuple(q / 1000.0 for q in v[7:10])
        acc = None if flags & 0x08 else tuple(q / 1000.0 for q in v[10:13])
        return cls(code, v[13], pos, quat, vel, acc, ts, flags)

    def payload(self) -> bytes:
        check_code(self.code, self.CODES, "FusedImu")
        pos = to_ints(self.position_m, 1e-3) if self.position_m else (0, 0, 0)
        quat = to_ints(self.quaternion_wxyz, 1.0 / _QUATERNION_SCALE) if self.quaternion_wxyz else (0, 0, 0, 0)
        vel = to_ints(self.velocity_mps, 1e-3) if self.velocity_mps else (0, 0, 0)
        acc = to_ints(self.acceleration_mps2, 1e-3) if self.acceleration_mps2 else (0, 0, 0)
        tail = _FUSED_TAIL64 if self.code == Code.FUSED_IMU_RT else _FUSED_TAIL32
        return _FUSED_HEAD.pack(*pos, *quat, *vel, *acc, self.address) + tail.pack(self.timestamp, self.flags)
