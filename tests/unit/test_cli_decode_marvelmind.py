"""``huskyloc decode marvelmind FILE``: JSON lines on stdout, counters on stderr."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from helpers.frames import E1, E1B, E4, E5, E6, E10
from huskyloc.cli import main


def _unknown_frame() -> bytes:
    from drivers.marvelmind.codec import encode_frame

    return encode_frame(0x47, 0x0019, b"\xaa")


def _corrupted(frame: bytes) -> bytes:
    bad = bytearray(frame)
    bad[8] ^= 0x10
    return bytes(bad)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[dict[str, Any]], list[str]]:
    code = main(argv)
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    return code, lines, captured.err.splitlines()


def test_decodes_a_capture_to_json_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capture = b"\xff\x47" + E1 + E1B + _corrupted(E4) + E4 + E5 + E6 + E10 + _unknown_frame() + E4[:9]
    path = tmp_path / "capture.bin"
    path.write_bytes(capture)
    code, lines, err = run(["decode", "marvelmind", str(path)], capsys)
    assert code == 0
    assert [(r["code"], r["name"]) for r in lines] == [
        (0x11, "position_mm"), (0x11, "position_mm"), (0x81, "position_mm_realtime"), (0x04, "raw_distances"),
        (0x06, "telemetry"), (0x0201, "waypoint"), (0x19, "unknown")]
    e1, e1b, e4, e5, e6, e10, _ = lines
    assert e1 == {**e1, "offset": 2, "x_m": 1.234, "y_m": -0.567, "z_m": 0.3, "address": 7, "valid": True,
                  "heading_deg": 123.4, "t_device": 123.456}
    assert e1b["valid"] is False and e1b["heading_deg"] is None
    assert e4["t_device"] == pytest.approx(1704067200.25) and e4["heading_deg"] == pytest.approx(359.9)
    assert e5["distances"][3] == {"beacon_address": 4, "distance_m": 0.0, "valid": False}
    assert e6["battery_v"] == 3.987 and e6["rssi_dbm"] == -62
    assert e10["movement"] == "move_to_point" and e10["target_m"] == [2.5, -1.2, 0.0]
    summary = json.loads(err[0])
    assert summary["frames_total"] == 6 and summary["unknown"] == {"0x0019": 1}
    assert summary["crc_failures"] >= 1 and summary["trailing_bytes"] == 9
    assert summary["bytes_in"] == len(capture)


def test_reads_stdin(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    stdin = io.TextIOWrapper(io.BytesIO(E4 * 3))
    monkeypatch.setattr(sys, "stdin", stdin)
    code, lines, _ = run(["decode", "marvelmind", "-"], capsys)
    assert code == 0 and [r["offset"] for r in lines] == [0, 33, 66]


def test_nmea_capture_is_explained(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nmea.txt"
    path.write_bytes(b"$GPVTG,0.0,T,,M,0.0,N,0.0,K,A*0D\r\n" * 3)
    code, lines, err = run(["decode", "marvelmind", str(path)], capsys)
    assert code == 0 and lines == []
    assert json.loads(err[0])["nmea_sentences"] == 3
    assert "NMEA mode" in err[1]


def test_missing_file_exits_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.bin"
    code = main(["decode", "marvelmind", str(missing)])
    assert code == 2 and str(missing) in capsys.readouterr().err
