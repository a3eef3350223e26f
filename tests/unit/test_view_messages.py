"""The message builders, decoded with protobuf's own descriptor handling from the schema each
message type carries (huskyloc.view.readback), not with the SDK that encoded them."""

from __future__ import annotations

import base64
import datetime as dt
import math

import numpy as np
import pytest
from foxglove.messages import Grid, Log, PoseInFrame

from huskyloc.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from huskyloc.view import messages as fm
from huskyloc.view.readback import decode, protobuf_decoder
from huskyloc.view.settings import ViewSettings, parse_view_address


def as_dict(message: object, cls: type) -> dict:
    schema = cls.get_schema()  # type: ignore[attr-defined]
    return dict(protobuf_decoder(schema.name, schema.data)(message.encode()))  # type: ignore[attr-defined]


def test_pose_in_frame_carries_the_pose_the_stamp_and_a_yaw_only_quaternion() -> None:
    t_ns = 1_797_000_000_123_456_789
    got = as_dict(fm.pose_in_frame(1.5, -2.0, math.pi / 2, t_ns), PoseInFrame)
    assert got["frame_id"] == "map"
    seconds = dt.datetime.fromtimestamp(1_797_000_000, dt.UTC).strftime("%Y-%m-%dT%H:%M:%S")
    assert got["timestamp"] == f"{seconds}.123456789Z"
    position = got["pose"]["position"]
    assert (position["x"], position["y"], position["z"]) == (1.5, -2.0, 0.0)
    q = got["pose"]["orientation"]
    assert q["x"] == 0.0 and q["y"] == 0.0
    assert q["z"] == pytest.approx(math.sqrt(0.5)) and q["w"] == pytest.approx(math.sqrt(0.5))


def test_grid_puts_row_zero_at_the_lower_edge_as_foxglove_expects() -> None:
    # our grid has row 0 at the top: the top row occupied, one unknown cell at the lower left
    grid = np.full((3, 4), FREE, np.int8)
    grid[0, :] = OCCUPIED
    grid[2, 0] = UNKNOWN
    occupancy = OccupancyMap(grid=grid, resolution_m=0.05, origin=(-1.0, 2.0, 0.0))
    got = as_dict(fm.grid_message(occupancy, 10), Grid)
    cells = np.frombuffer(base64.b64decode(got["data"]), np.int8).reshape(3, 4)
    assert cells[0, 0] == UNKNOWN  # Foxglove's first row is at the origin (lower edge)
    assert (cells[2] == OCCUPIED).all()
    assert got["column_count"] == 4 and got["row_stride"] == 4 and got["cell_stride"] == 1
    assert got["cell_size"] == {"x": 0.05, "y": 0.05}
    assert got["pose"]["position"]["x"] == -1.0 and got["pose"]["position"]["y"] == 2.0
    assert got["fields"] == [{"name": "occupancy", "offset": 0, "type": "INT8"}]


def test_log_message_names_the_event_its_fields_and_level() -> None:
    got = as_dict(fm.log_message({"event": "nav.reached", "level": "warning", "logger": "huskyloc.nav",
                                  "timestamp": "x", "visit": 3, "distance_m": 0.25}, 5), Log)
    assert got["message"] == "nav.reached visit=3 distance_m=0.25"
    assert got["level"] == "WARNING" and got["name"] == "huskyloc.nav"


def test_json_status_decodes_as_json() -> None:
    assert decode("json", "huskyloc.Status", b"", b'{"state": "drive"}') == {"state": "drive"}
    with pytest.raises(ValueError, match="unsupported"):
        decode("cbor", "", b"", b"")


@pytest.mark.parametrize(("text", "expected"), [
    ("8765", ("127.0.0.1", 8765)), ("0", ("127.0.0.1", 0)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("localhost:1", ("localhost", 1)), ("[::1]:8765", ("::1", 8765)),
])
def test_view_address(text: str, expected: tuple[str, int]) -> None:
    assert parse_view_address(text) == expected


@pytest.mark.parametrize("text", ["", "port", "70000", "::1:8765", ":8765", "host:", "-1"])
def test_bad_view_address_is_refused_with_the_text(text: str) -> None:
    with pytest.raises(ValueError, match=r"expected|IPv6|above|empty"):
        parse_view_address(text)


@pytest.mark.parametrize("bad", [{"port": 70000}, {"host": ""}, {"camera_max_hz": 0.0}, {"queue_size": 0},
                                 {"jpeg_quality": 0}, {"flush_interval_s": -1.0}])
def test_view_settings_refuse_nonsense(bad: dict) -> None:
    with pytest.raises(ValueError, match="view"):
        ViewSettings(**bad)


def test_view_argument_becomes_overrides_and_bad_addresses_exit_two(capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    from huskyloc.config import load_config
    from huskyloc.view.settings import add_view_argument, settings_from_config, view_overrides

    parser = argparse.ArgumentParser(prog="huskyloc nav")
    add_view_argument(parser)
    assert view_overrides(parser.parse_args([])) == []
    args = parser.parse_args(["--view", "[::1]:9001"])
    assert view_overrides(args) == ["view.enabled=true", "view.host='::1'", "view.port=9001"]
    settings = settings_from_config(load_config(None, view_overrides(args)).view)
    assert (settings.enabled, settings.host, settings.port, settings.record) == (True, "::1", 9001, True)
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--view", "localhost:99999"])
    assert exit_info.value.code == 2
    assert "99999" in capsys.readouterr().err


@pytest.mark.parametrize(("host", "loopback"), [("127.0.0.1", True), ("127.0.0.2", True), ("::1", True),
                                                ("localhost", True), ("0.0.0.0", False), ("::", False),
                                                ("192.168.1.20", False), ("robot.local", False)])
def test_loopback_hosts(host: str, loopback: bool) -> None:
    from huskyloc.view.settings import is_loopback_host

    assert is_loopback_host(host) is loopback
