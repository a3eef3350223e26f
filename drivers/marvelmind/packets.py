"""Every packet of the Marvelmind streaming protocol (spec §3) as a frozen dataclass, with the
payload layout in both directions: ``Packet.from_payload(code, payload)`` decodes (raising
:class:`MalformedPacketError` for a payload that does not fit the layout) and
``packet.payload()`` encodes. Framing (header, CRC) lives in :mod:`drivers.marvelmind.codec`.

Units: metres, seconds, radians, volts in the fields; the raw device words that carry
several meanings (``flags``, the orientation word, timestamps) are kept as integers so a
packet re-encodes to the same bytes, with properties that interpret them (``valid``,
``heading_deg``, ``t_device_s``). Parts the device flags as "not available" decode to
``None``, never to a zero that looks like data.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from drivers.marvelmind._common import (
    KIND_STREAM,
    KIND_USER,
    PACKET_NAMES,
    Code,
    MalformedPacketError,
    is_realtime,
)
from drivers.marvelmind.positions import Position, Quality, StationaryBeacon, StationaryBeacons, Telemetry
from drivers.marvelmind.sensors import DistanceItem, FusedImu, RawDistances, RawImu
from drivers.marvelmind.user_frames import MOVEMENT_NAMES, UserPayload, Waypoint, ZoneItem

__all__ = [
    "KIND_STREAM",
    "KIND_USER",
    "MOVEMENT_NAMES",
    "PACKET_NAMES",
    "Code",
    "DistanceItem",
    "FusedImu",
    "MalformedPacketError",
    "Packet",
    "Position",
    "Quality",
    "RawDistances",
    "RawImu",
    "StationaryBeacon",
    "StationaryBeacons",
    "Telemetry",
    "UnknownPacket",
    "UserPayload",
    "Waypoint",
    "ZoneItem",
    "decode_payload",
    "is_realtime",
    "packet_name",
]


@dataclass(frozen=True, slots=True)
class UnknownPacket:
    """A frame with a good CRC and a code we do not know (only emitted on request)."""

    kind: int
    code: int
    data: bytes

    def payload(self) -> bytes:
        return self.data


Packet = (Position | StationaryBeacons | RawImu | RawDistances | FusedImu | Telemetry | Quality
          | Waypoint | ZoneItem | UserPayload | UnknownPacket)

_KnownPacket = type[Position | StationaryBeacons | RawImu | RawDistances | FusedImu | Telemetry | Quality
                    | Waypoint | ZoneItem | UserPayload]
_CLASSES: dict[int, _KnownPacket] = {
    code: cls
    for cls in (Position, StationaryBeacons, RawImu, RawDistances, FusedImu, Telemetry, Quality,
                Waypoint, ZoneItem, UserPayload)
    for code in cls.CODES
}


def decode_payload(code: int, payload: bytes) -> Packet | None:
    """The packet for a known ``code`` (``None`` for an unknown one). The payload must have at
    least the code's base size (the codec's header check guarantees it)."""
    cls = _CLASSES.get(code)
    if cls is None:
        return None
    try:
        return cls.from_payload(code, payload)
    except (struct.error, IndexError) as exc:
        raise MalformedPacketError(f"0x{code:04X}: {exc}") from exc


def packet_name(packet: Packet) -> str:
    return PACKET_NAMES.get(packet.code, "unknown")
