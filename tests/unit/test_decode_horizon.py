"""``decode_stream`` of the horizon decoder on the spec's worked frames (spec §7)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from helpers.frames import ACK_BAD_TYPE, FRAME_H, FRAME_J, FRAME_K
from huskyloc.cli import main
from huskyloc.cli.decode_horizon import decode_stream

CAPTURE = bytes.fromhex(FRAME_H) + b"\x00\xaa\x13" + bytes.fromhex(FRAME_J + ACK_BAD_TYPE + FRAME_K) + b"\xaa\x0d"



def decode(data: bytes, chunk: int = 7, **kwargs: str) -> tuple[list[dict[str, object]], dict[str, object]]:
    out, err = io.StringIO(), io.StringIO()
    chunks = [data[i:i + chunk] for i in range(0, len(data), chunk)]
    assert decode_stream(chunks, out, err, **kwargs) == 0  # type: ignore[arg-type]
    records = [json.loads(line) for line in out.getvalue().splitlines()]
    return records, json.loads(err.getvalue())


def test_mcu_capture_to_json_lines() -> None:
    records, summary = decode(CAPTURE)
    assert [r["name"] for r in records] == ["DATA_ENCODER", "DATA_SAFETY_SYSTEM", "ACK", "DATA_SYSTEM_STATUS"]
    encoders, safety, ack, status = records
    assert encoders["type"] == 0x8800 and encoders["offset"] == 0 and encoders["timestamp"] == 123456
    assert encoders["travel_m"] == [1.234, -0.5] and encoders["speed_mps"] == [0.5, -0.25]
    assert safety["flags"] == 8 and safety["estop"] is True and safety["lockout"] is False
    assert safety["offset"] == 30
    assert ack["acked_name"] == "SET_ACKERMANN_SETPT" and ack["errors"] == ["bad_type"] and ack["ok"] is False
    assert status["voltages_v"] == [25.61, 25.4, 25.38] and status["currents_a"] == [1.2, 0.55, 0.6]
    assert status["temperatures_c"] == [31.5, 32.0, 29.25, 30.0] and status["uptime_ms"] == 60000
    assert summary["frames"] == 4 and summary["trailing_bytes"] == 2 and summary["bytes_in"] == len(CAPTURE)
    assert summary["skipped_bytes"] == 5  # 3 noise bytes + the 2 trailing ones


def test_host_capture_decodes_commands_and_requests() -> None:
    wheels = "AA 13 EC 00 00 00 00 00 00 00 02 55 E2 FF 1E 00 2C 01 2C 01 BE 4F"
    request = "AA 0D F2 00 00 00 00 00 00 00 48 55 0A 00 B7 AC"
    records, _ = decode(bytes.fromhex(wheels + request), source="host")
    assert records[0]["name"] == "SET_DIFF_WHEEL_SPEEDS" and records[0]["speed_mps"] == [-0.3, 0.3]
    assert records[0]["accel_mps2"] == [3.0, 3.0]
    assert records[1]["data_name"] == "DATA_ENCODER" and records[1]["frequency_hz"] == 10
    assert records[1]["mode"] == "subscribe"


def test_malformed_payload_is_reported_not_fatal() -> None:
    from drivers.husky.horizon import encode_frame

    records, summary = decode(encode_frame(0x8800, b"\x02\x00"))
    assert "error" in records[0] and records[0]["payload_hex"] == "0200" and summary["bad_payloads"] == 1


def test_cli_verb_reads_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capture = tmp_path / "husky.bin"
    capture.write_bytes(CAPTURE)
    assert main(["decode", "horizon", str(capture)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and json.loads(lines[0])["name"] == "DATA_ENCODER"
