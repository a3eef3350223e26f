"""Frames of type 0x4A, "device writes to user device" (spec §3.12): waypoint items, geofence
zone items and relayed user payload. The host should acknowledge 0x02xx frames
(:func:`drivers.marvelmind.codec.encode_ack`)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

from drivers.marvelmind._common import Code, to_ints

__all__ = ["MOVEMENT_NAMES", "UserPayload", "Waypoint", "ZoneItem"]

# -- 0x4A frames (device -> user device; the host should acknowledge) --------------------------
MOVEMENT_NAMES = ("forward", "backward", "rotate_right", "rotate_left", "pause", "repeat",
                  "move_to_point", "set_speed")
_WAYPOINT = struct.Struct("<BBBhhh3x")
_ZONE_HEAD = struct.Struct("<5B")
_ZONE_POINT = struct.Struct("<ii")


@dataclass(frozen=True, slots=True)
class Waypoint:
    """One movement-path item, code 0x0201. The meaning of the params depends on the type:
    0/1 distance cm, 2/3 angle deg, 4 pause ms, 6 target X/Y/Z cm, 7 speed %."""

    code: int
    movement_type: int
    item_index: int
    total_items: int
    param1: int
    param2: int
    param3: int

    CODES: ClassVar[frozenset[int]] = frozenset({Code.WAYPOINT})

    @property
    def movement(self) -> str:
        t = self.movement_type
        return MOVEMENT_NAMES[t] if t < len(MOVEMENT_NAMES) else f"type_{t}"

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> Waypoint:
        return cls(code, *_WAYPOINT.unpack_from(payload))

    def payload(self) -> bytes:
        return _WAYPOINT.pack(self.movement_type, self.item_index, self.total_items,
                              self.param1, self.param2, self.param3)


@dataclass(frozen=True, slots=True)
class ZoneItem:
    """One geofence-zone item, code 0x0202 (field order UNCONFIRMED, spec §3.12)."""

    code: int
    zone_index: int
    point_count: int
    first_point_index: int
    flags: int
    zone_count: int
    #: the four point slots of the frame; see :attr:`points_in_frame`
    points_m: tuple[tuple[float, float], ...]

    CODES: ClassVar[frozenset[int]] = frozenset({Code.ZONE})

    @property
    def points_in_frame(self) -> tuple[tuple[float, float], ...]:
        used = max(0, min(len(self.points_m), self.point_count - self.first_point_index))
        return self.points_m[:used]

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> ZoneItem:
        zone_index, point_count, first_point, flags, zone_count = _ZONE_HEAD.unpack_from(payload)
        points = tuple((x / 1000.0, y / 1000.0) for x, y in
                       (_ZONE_POINT.unpack_from(payload, _ZONE_HEAD.size + 8 * i) for i in range(4)))
        return cls(code, zone_index, point_count, first_point, flags, zone_count, points)

    def payload(self) -> bytes:
        if len(self.points_m) != 4:
            raise ValueError("ZoneItem: a frame carries exactly four point slots")
        body = _ZONE_HEAD.pack(self.zone_index, self.point_count, self.first_point_index, self.flags,
                               self.zone_count)
        return body + b"".join(_ZONE_POINT.pack(*to_ints(p, 1e-3)) for p in self.points_m)


_USER_TS = struct.Struct("<q")


@dataclass(frozen=True, slots=True)
class UserPayload:
    """Bytes relayed from a user device through the system, code 0x0280."""

    code: int
    timestamp: int
    data: bytes

    CODES: ClassVar[frozenset[int]] = frozenset({Code.USER_PAYLOAD})

    @property
    def t_device_s(self) -> float:
        return self.timestamp / 1000.0

    @classmethod
    def from_payload(cls, code: int, payload: bytes) -> UserPayload:
        (ts,) = _USER_TS.unpack_from(payload)
        return cls(code, ts, bytes(payload[_USER_TS.size:]))

    def payload(self) -> bytes:
        return _USER_TS.pack(self.timestamp) + self.data
