"""``huskyloc decode marvelmind FILE``: one JSON object per decoded frame on stdout, the codec's
counters as one JSON line on stderr.

Every line has ``offset`` (byte offset of the frame in the input), ``code`` and ``name``.
Position frames add ``x_m``, ``y_m``, ``z_m``, ``address``, ``valid``, ``heading_deg`` (float,
or null when the device says "not applicable") and ``t_device`` (device time in seconds:
Unix time for the real-time codes, time since wake-up otherwise). Other frames carry their
fields with units in the names (``battery_v``, ``distance_m``, ``accel_mps2``...).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from typing import Any, TextIO

from drivers.marvelmind.codec import MarvelmindCodec
from drivers.marvelmind.packets import (
    FusedImu,
    Packet,
    Position,
    Quality,
    RawDistances,
    RawImu,
    StationaryBeacons,
    Telemetry,
    UnknownPacket,
    UserPayload,
    Waypoint,
    ZoneItem,
    packet_name,
)

__all__ = ["decode_stream", "packet_record"]


def decode_stream(chunks: Iterable[bytes], out: TextIO, err: TextIO) -> int:
    """Decode a raw capture given as chunks; returns the exit status (0)."""
    codec = MarvelmindCodec(emit_unknown=True)
    def write(decoded: list[tuple[int, Packet]]) -> None:
        for offset, packet in decoded:
            record = {"offset": offset, **packet_record(packet)}
            out.write(json.dumps(record, allow_nan=False) + "\n")
        out.flush()

    for chunk in chunks:
        write(codec.feed_with_offsets(chunk))
    trailing = codec.pending_bytes
    # the end of the file is a stall: frames held behind an incomplete candidate come out
    write(codec.stall_with_offsets())
    summary = {"summary": "marvelmind", **codec.counters.as_dict(), "trailing_bytes": trailing}
    err.write(json.dumps(summary) + "\n")
    counters = codec.counters
    if counters.frames_total == 0 and counters.nmea_sentences > 0:
        err.write("note: the input holds NMEA 0183 sentences and no binary frames: the device was in "
                  "NMEA mode (Dashboard > Interfaces > protocol)\n")
    return 0


def packet_record(packet: Packet) -> dict[str, Any]:
    """Plain JSON data for one packet: ``code``, ``name`` and the decoded fields."""
    head: dict[str, Any] = {"code": packet.code, "name": packet_name(packet)}
    body = _RECORDS[type(packet)](packet)
    return head | body


def _position(p: Position) -> dict[str, Any]:
    record: dict[str, Any] = {
        "x_m": p.x_m, "y_m": p.y_m, "z_m": p.z_m, "address": p.address, "valid": p.valid,
        "heading_deg": p.heading_deg, "t_device": p.t_device_s, "latency_ms": p.latency_ms,
        "pair_centre": p.pair_centre, "other_hedgehog": p.about_other, "flags": p.flags,
        "timestamp_raw": p.timestamp,
    }
    if p.speed_mps is not None:
        record["speed_mps"] = list(p.speed_mps)
    if p.extension:
        record["extension_hex"] = p.extension.hex()
    return record


def _beacons(p: StationaryBeacons) -> dict[str, Any]:
    return {"beacons": [{"address": b.address, "x_m": b.x_m, "y_m": b.y_m, "z_m": b.z_m, "valid": b.valid}
                        for b in p.beacons]}


def _vector(v: tuple[float, ...] | None) -> list[float] | None:
    return None if v is None else list(v)


def _raw_imu(p: RawImu) -> dict[str, Any]:
    return {"address": p.address, "accel_mps2": _vector(p.accel_mps2), "gyro_radps": _vector(p.gyro_radps),
            "compass_gauss": _vector(p.compass_gauss), "t_device_s": p.t_device_s, "flags": p.flags}


def _distances(p: RawDistances) -> dict[str, Any]:
    return {"address": p.address,
            "distances": [{"beacon_address": i.beacon_address, "distance_m": i.distance_m, "valid": i.valid}
                          for i in p.items],
            "t_device_s": p.t_device_s, "latency_ms": p.latency_ms}


def _fused(p: FusedImu) -> dict[str, Any]:
    return {"address": p.address, "position_m": _vector(p.position_m),
            "quaternion_wxyz": _vector(p.quaternion_wxyz), "yaw_rad": p.yaw_rad,
            "velocity_mps": _vector(p.velocity_mps), "acceleration_mps2": _vector(p.acceleration_mps2),
            "t_device_s": p.t_device_s, "flags": p.flags}


def _waypoint(p: Waypoint) -> dict[str, Any]:
    record: dict[str, Any] = {"movement": p.movement, "movement_type": p.movement_type,
                              "item_index": p.item_index, "total_items": p.total_items,
                              "param1": p.param1, "param2": p.param2, "param3": p.param3}
    t = p.movement_type
    if t in (0, 1):
        record["distance_m"] = p.param1 / 100.0
    elif t in (2, 3):
        record["angle_deg"] = float(p.param1)
    elif t == 4:
        record["pause_s"] = p.param1 / 1000.0
    elif t == 6:
        record["target_m"] = [p.param1 / 100.0, p.param2 / 100.0, p.param3 / 100.0]
    elif t == 7:
        record["speed_pct"] = p.param1
    return record


def _zone(p: ZoneItem) -> dict[str, Any]:
    return {"zone_index": p.zone_index, "point_count": p.point_count, "first_point_index": p.first_point_index,
            "flags": p.flags, "zone_count": p.zone_count, "points_m": [list(pt) for pt in p.points_in_frame]}


_RECORDS: dict[type, Callable[[Any], dict[str, Any]]] = {
    Position: _position,
    StationaryBeacons: _beacons,
    RawImu: _raw_imu,
    RawDistances: _distances,
    FusedImu: _fused,
    Telemetry: lambda p: {"address": p.address, "battery_v": p.battery_v, "rssi_dbm": p.rssi_dbm},
    Quality: lambda p: {"address": p.address, "quality_pct": p.quality_pct, "geofence_zone": p.geofence_zone},
    Waypoint: _waypoint,
    ZoneItem: _zone,
    UserPayload: lambda p: {"t_device_s": p.t_device_s, "data_hex": p.data.hex()},
    UnknownPacket: lambda p: {"kind": p.kind, "payload_hex": p.data.hex()},
}
