"""``huskyloc decode horizon FILE``: a raw capture of a Husky A200 serial line to JSON lines.

One object per valid frame on stdout: ``offset`` (byte offset in the input), ``type`` (the u16
TYPE as an integer), ``name`` (spec §5.1), ``timestamp`` and ``frame_flags`` (the header's
FLAGS byte), then the decoded fields
with units in their names. Encoders carry ``travel_m`` and ``speed_mps`` (lists, index 0 =
left); safety carries ``flags`` (the integer) and one boolean per named flag (``estop``,
``lockout``, ...); system status carries ``voltages_v``, ``currents_a``, ``temperatures_c``.
The parser's counters go to stderr as one JSON line.

The capture is read as the MCU's output (``source="mcu"``): frames below ``0x8000`` are
ACKs. A capture of the host's output (``source="host"``) decodes them as commands and
requests instead; on the wire the two cannot be told apart (a request and its ACK have the
same TYPE and a 2-byte payload).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from typing import Any, Literal, TextIO

from drivers.errors import ProtocolError
from drivers.husky.horizon import HorizonFrame, HorizonParser
from drivers.husky.horizon_messages import (
    FREQ_ONESHOT,
    FREQ_UNSUBSCRIBE,
    Ack,
    AckResult,
    DiffWheelSpeeds,
    Echo,
    Encoders,
    FirmwareInfo,
    MaxAccel,
    MaxSpeed,
    PlatformInfo,
    PlatformName,
    PowerSystem,
    Request,
    SafetySystem,
    SystemStatus,
    UnknownCommand,
    UnknownData,
    decode_host_frame,
    decode_mcu_frame,
    message_name,
)

__all__ = ["decode_stream", "frame_record"]


def decode_stream(chunks: Iterable[bytes], out: TextIO, err: TextIO, *,
                  source: Literal["mcu", "host"] = "mcu") -> int:
    """Decode a raw capture given as chunks; returns the exit status (0)."""
    parser = HorizonParser()
    bad_payloads = 0
    for chunk in chunks:
        for offset, frame in parser.feed_with_offsets(chunk):
            record = {"offset": offset, **frame_record(frame, source)}
            bad_payloads += "error" in record
            out.write(json.dumps(record, allow_nan=False) + "\n")
        out.flush()
    trailing = parser.flush()
    summary = {"summary": "horizon", "source": source, **parser.counters.as_dict(), "bad_payloads": bad_payloads,
               "trailing_bytes": trailing}
    err.write(json.dumps(summary) + "\n")
    return 0


def frame_record(frame: HorizonFrame, source: Literal["mcu", "host"] = "mcu") -> dict[str, Any]:
    """Plain JSON data for one frame: ``type``, ``name``, header fields and the payload's."""
    head: dict[str, Any] = {"type": frame.msg_type, "name": message_name(frame.msg_type),
                            "timestamp": frame.timestamp, "frame_flags": frame.flags}
    try:
        message = decode_mcu_frame(frame) if source == "mcu" or frame.is_data else decode_host_frame(frame)
    except ProtocolError as exc:
        return head | {"error": str(exc), "payload_hex": frame.payload.hex()}
    if isinstance(message, Ack):
        head["name"] = "ACK"
        head["acked_name"] = message_name(message.acked_type)
    return head | _RECORDS[type(message)](message)


def _ack(message: Ack) -> dict[str, Any]:
    names = [str(bit.name).lower() for bit in AckResult if bit.value and message.result & bit]
    return {"acked_type": message.acked_type, "result": int(message.result), "ok": message.ok, "errors": names}


def _safety(message: SafetySystem) -> dict[str, Any]:
    return {"flags": message.flags, **message.named}


def _status(message: SystemStatus) -> dict[str, Any]:
    return {"uptime_ms": message.uptime_ms, "voltages_v": list(message.voltages_v),
            "currents_a": list(message.currents_a), "temperatures_c": list(message.temperatures_c)}


def _power(message: PowerSystem) -> dict[str, Any]:
    return {"charges": list(message.charges), "capacities_wh": list(message.capacities_wh),
            "descriptions": list(message.descriptions),
            "present": [message.present(i) for i in range(len(message.charges))]}


def _wheels(message: DiffWheelSpeeds) -> dict[str, Any]:
    return {"speed_mps": [message.left_mps, message.right_mps],
            "accel_mps2": [message.left_accel_mps2, message.right_accel_mps2]}


def _request(message: Request) -> dict[str, Any]:
    mode = {FREQ_ONESHOT: "oneshot", FREQ_UNSUBSCRIBE: "unsubscribe"}.get(message.frequency_hz, "subscribe")
    return {"data_type": message.data_type, "data_name": message_name(message.data_type),
            "frequency_hz": message.frequency_hz, "mode": mode}


def _firmware(message: FirmwareInfo) -> dict[str, Any]:
    return {"firmware": f"{message.firmware_major}.{message.firmware_minor}",
            "protocol": f"{message.protocol_major}.{message.protocol_minor}",
            "build_time_raw": message.build_time, "build": message.build_fields}


_RECORDS: dict[type, Callable[[Any], dict[str, Any]]] = {
    Ack: _ack,
    Echo: lambda m: {},
    Encoders: lambda m: {"travel_m": list(m.travel_m), "speed_mps": list(m.speed_mps)},
    SafetySystem: _safety,
    SystemStatus: _status,
    PowerSystem: _power,
    PlatformInfo: lambda m: {"model": m.model, "revision": m.revision, "serial": m.serial},
    PlatformName: lambda m: {"platform_name": m.name},
    FirmwareInfo: _firmware,
    DiffWheelSpeeds: _wheels,
    Request: _request,
    MaxSpeed: lambda m: {"forward_mps": m.forward, "reverse_mps": m.reverse},
    MaxAccel: lambda m: {"forward_mps2": m.forward, "reverse_mps2": m.reverse},
    UnknownData: lambda m: {"payload_hex": m.payload.hex()},
    UnknownCommand: lambda m: {"payload_hex": m.payload.hex()},
}
