"""Marvelmind Indoor "GPS" (ultrasonic beacons): spec ``shared/specs/marvelmind.md``.

- :mod:`drivers.marvelmind.crc`: CRC-16/MODBUS;
- :mod:`drivers.marvelmind.packets`: one frozen dataclass per packet of spec §3;
- :mod:`drivers.marvelmind.codec`: the pure push decoder and the frame encoders;
- :mod:`drivers.marvelmind.reader`: :class:`~drivers.marvelmind.reader.MarvelmindBeacon`, the
  :class:`~drivers.contracts.Beacon` over ``serial.serial_for_url`` (imports pyserial, so it is
  not imported here);
- :mod:`drivers.marvelmind.replay`: :class:`~drivers.marvelmind.replay.ReplayBeacon`, a recorded
  run (a dataset's poses, a raw byte capture) played back as a beacon (``beacon.backend: replay``).
"""

from drivers.marvelmind.codec import (
    CodecCounters,
    MarvelmindCodec,
    encode,
    encode_ack,
    encode_frame,
    encode_nak,
)
from drivers.marvelmind.crc import crc16_modbus
from drivers.marvelmind.packets import (
    Code,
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
)

__all__ = [
    "Code",
    "CodecCounters",
    "FusedImu",
    "MarvelmindCodec",
    "Packet",
    "Position",
    "Quality",
    "RawDistances",
    "RawImu",
    "StationaryBeacons",
    "Telemetry",
    "UnknownPacket",
    "UserPayload",
    "Waypoint",
    "ZoneItem",
    "crc16_modbus",
    "encode",
    "encode_ack",
    "encode_frame",
    "encode_nak",
]
