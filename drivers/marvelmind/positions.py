"""Position, stationary-beacon map, telemetry and quality packets (spec §3.1–3.6, §3.10).

Coordinates are metres; the flags byte, orientation word and timestamp stay raw integers so
a packet re-encodes to the same bytes, with properties that interpret them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import ClassVar

from drivers.marvelmind._common import Code, MalformedPacketError, check_code, device_time_s, to_ints

__all__ = ["Position", "Quality", "StationaryBeacon", "StationaryBeacons", "Telemetry"]

_FLAG_UNAVAILABLE = 0x01
_FLAG_TIMESTAMP_MS = 0x02
_FLAG_OTHER_HEDGEHOG = 0x40
_ORIENT_PAIR_CENTRE = 0x1000
_ORIENT_NOT_APPLICABLE = 0x2000
_ORIENT_VALUE_MASK = 0x0FFF
_ORIENT_FULL_TURN = 3600  # decidegrees
_EXT_SPEED = 1

# -- positions ---------------------------------------------------------------------------------
_POS_CM = struct.Struct("<IhhhBBHH")
_POS_MM = struct.Struct("<IiiiBBHH")
_POS_RT = struct.Struct("<qiiiBBHH")
_SPEED = struct.Struct("<Bhhh")


@dataclass(frozen=True, slots=True)
class Position:
    """Hedgehog position, codes 0x0001 (cm), 0x0011 (mm) and 0x0081 (mm, real-time clock)."""

    code: int
    address: int
    x_m: float
    y_m: float
    z_m: float
    flags: int
    #: raw orientation word (§3.3); see :attr:`heading_deg`
    orientation: int
    #: raw device timestamp: ms since wake-up, 1/64 s on old firmware, Unix ms for 0x0081
    timestamp: int
    latency_ms: int
    #: 0x0081 speed extension record (VX, VY, VZ), when present
    speed_mps: tuple[float, float, float] | None = None
    #: extension bytes after the records we understand (kept so the packet re-encodes)
    extension: bytes = b""

    CODES: ClassVar[frozenset[int]] = frozenset({Code.POSITION_CM, Code.POSITION_MM, Code.POSITION_RT})

    @property
    def valid(self) -> bool:
        """False when the device says the coordinates are unavailable (flags bit 0)."""
        return not self.flags & _FLAG_UNAVAILABLE

    @property
    def heading_deg(self) -> float | None:
        """Pair orientation in degrees [0, 360), or ``None`` when not applicable (bit 13) or
        out of range: the 12-bit field holds decidegrees 0...3600 (3600 is 0°, spec §3.3);
        3601...4095 is no heading, not something to wrap modulo 3600 into a plausible one."""
        if self.orientation & _ORIENT_NOT_APPLICABLE:
            return None
        decideg = self.orientation & _ORIENT_VALUE_MASK
        if decideg > _ORIENT_FULL_TURN:
            return None
        return (decideg % _ORIENT_FULL_TURN) / 10.0

    @property
    def heading_rad(self) -> float | None:
        """:attr:`heading_deg` in radians, wrapped to (-pi, pi]."""
        deg = self.heading_deg
        if deg is None:
            return None
        return math.radians(deg - 360.0 if deg > 180.0 else deg)

    @property
    def pair_centre(self) -> bool:
        """True when the coordinates are those of the centre of a hedgehog pair (bit 12)."""
        return bool(self.orientation & _ORIENT_PAIR_CENTRE)

    @property
    def about_other(self) -> bool:
        """True when the packet describes another hedgehog than the sender (flags bit 6)."""
        return bool(self.flags & _FLAG_OTHER_HEDGEHOG)

    @property
    def realtime(self) -> bool:
        return self.code == Code.POSITION_RT

    @property
    def t_device_s(self) -> float:
        """Device time in seconds (Unix time for 0x0081; since wake-up otherwise)."""
        return device_time_s(self.timestamp, ms=self.realtime or bool(self.flags & _FLAG_TIMESTAMP_MS))

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> Position:
        layout, scale = {Code.POSITION_CM: (_POS_CM, 100.0), Code.POSITION_MM: (_POS_MM, 1000.0),
                         Code.POSITION_RT: (_POS_RT, 1000.0)}[Code(code)]
        ts, x, y, z, flags, address, orient, latency = layout.unpack_from(payload)
        speed, extension = _parse_extension(payload[layout.size:])
        return cls(code, address, x / scale, y / scale, z / scale, flags, orient, ts, latency,
                   speed, extension)

    def payload(self) -> bytes:
        check_code(self.code, self.CODES, "Position")
        layout, scale = {Code.POSITION_CM: (_POS_CM, 100.0), Code.POSITION_MM: (_POS_MM, 1000.0),
                         Code.POSITION_RT: (_POS_RT, 1000.0)}[Code(self.code)]
        x, y, z = to_ints((self.x_m, self.y_m, self.z_m), 1.0 / scale)
        body = layout.pack(self.timestamp, x, y, z, self.flags, self.address, self.orientation, self.latency_ms)
        if self.speed_mps is not None:
            body += _SPEED.pack(_EXT_SPEED, *to_ints(self.speed_mps, 1e-3))
        return body + self.extension


def _parse_extension(rest: bytes) -> tuple[tuple[float, float, float] | None, bytes]:
    """Known extension records (only speed, sub-id 1); an unknown sub-id ends parsing (§3.5)."""
    speed: tuple[float, float, float] | None = None
    offset = 0
    while offset < len(rest) and rest[offset] == _EXT_SPEED and offset + _SPEED.size <= len(rest):
        _, vx, vy, vz = _SPEED.unpack_from(rest, offset)
        speed = (vx / 1000.0, vy / 1000.0, vz / 1000.0)
        offset += _SPEED.size
    return speed, bytes(rest[offset:])


# -- stationary beacons ------------------------------------------------------------------------
_BEACON_CM = struct.Struct("<BhhhB")
_BEACON_MM = struct.Struct("<BiiiB")


@dataclass(frozen=True, slots=True)
class StationaryBeacon:
    address: int
    x_m: float
    y_m: float
    z_m: float
    #: mm records: bit 0 = location not applicable; cm records: the reserved byte
    flags: int = 0

    @property
    def valid(self) -> bool:
        return not self.flags & 0x01


@dataclass(frozen=True, slots=True)
class StationaryBeacons:
    """The map of stationary beacons, codes 0x0002 (cm) and 0x0012 (mm)."""

    code: int
    beacons: tuple[StationaryBeacon, ...]

    CODES: ClassVar[frozenset[int]] = frozenset({Code.BEACONS_CM, Code.BEACONS_MM})

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> StationaryBeacons:
        layout, scale = (_BEACON_CM, 100.0) if code == Code.BEACONS_CM else (_BEACON_MM, 1000.0)
        count = payload[0]
        if len(payload) != 1 + count * layout.size:
            raise MalformedPacketError(
                f"0x{code:04X}: {count} beacons need {1 + count * layout.size} bytes, got {len(payload)}")
        beacons = []
        for i in range(count):
            address, x, y, z, flags = layout.unpack_from(payload, 1 + i * layout.size)
            beacons.append(StationaryBeacon(address, x / scale, y / scale, z / scale, flags))
        return cls(code, tuple(beacons))

    def payload(self) -> bytes:
        check_code(self.code, self.CODES, "StationaryBeacons")
        layout, scale = (_BEACON_CM, 100.0) if self.code == Code.BEACONS_CM else (_BEACON_MM, 1000.0)
        body = bytearray([len(self.beacons)])
        for b in self.beacons:
            body += layout.pack(b.address, *to_ints((b.x_m, b.y_m, b.z_m), 1.0 / scale), b.flags)
        return bytes(body)


# -- telemetry and quality ---------------------------------------------------------------------
_TELEMETRY = struct.Struct("<HbB12x")
_QUALITY = struct.Struct("<BBB13x")


@dataclass(frozen=True, slots=True)
class Telemetry:
    """Battery and radio, code 0x0006."""

    code: int
    address: int
    battery_v: float
    rssi_dbm: int

    CODES: ClassVar[frozenset[int]] = frozenset({Code.TELEMETRY})

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> Telemetry:
        battery_mv, rssi, address = _TELEMETRY.unpack_from(payload)
        return cls(code, address, battery_mv / 1000.0, rssi)

    def payload(self) -> bytes:
        return _TELEMETRY.pack(round(self.battery_v * 1000.0), self.rssi_dbm, self.address)


@dataclass(frozen=True, slots=True)
class Quality:
    """Positioning quality and geofence alarm, code 0x0007."""

    code: int
    address: int
    quality_pct: int
    #: 0 = no alarm, else the index of the zone
    geofence_zone: int

    CODES: ClassVar[frozenset[int]] = frozenset({Code.QUALITY})

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> Quality:
        return cls(code, *_QUALITY.unpack_from(payload))

    def payload(self) -> bytes:
        return _QUALITY.pack(self.address, self.quality_pct, self.geofence_zone)
