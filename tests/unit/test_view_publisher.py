"""ViewPublisher → MCAP, read back with the ``mcap`` reader library (not the SDK): channels,
schemas, message counts and timestamps; the bounded queue drops and counts instead of blocking."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest
import structlog

from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.view.logs import forward_logs
from huskyloc.view.publisher import MAX_FRAMES_IN_FLIGHT, TOPICS, ViewPublisher
from huskyloc.view.readback import read_recording
from huskyloc.view.settings import ViewSettings

#: a scripted monotonic clock and a fixed wall clock: stamps are exact integers
MONO0_S = 1000.0
WALL0_S = 1_797_000_000.0
OFFSET_NS = round(WALL0_S * 1e9) - round(MONO0_S * 1e9)

SCHEMAS = {"/camera/image": "foxglove.CompressedImage", "/map": "foxglove.Grid", "/map/inflated": "foxglove.Grid",
           "/pose/estimate": "foxglove.PoseInFrame", "/pose/truth": "foxglove.PoseInFrame",
           "/pose/odometry": "foxglove.PoseInFrame", "/pose/belief": "foxglove.PoseInFrame",
           "/tf": "foxglove.FrameTransform",
           "/scene/route": "foxglove.SceneUpdate", "/scene/plan": "foxglove.SceneUpdate",
           "/scene/driven": "foxglove.SceneUpdate", "/scene/samples": "foxglove.SceneUpdate",
           "/status": "huskyloc.Status", "/log": "foxglove.Log"}


class ScriptedClock:
    def __init__(self) -> None:
        self.t_s = MONO0_S

    def __call__(self) -> float:
        return self.t_s


def small_map() -> OccupancyMap:
    grid = np.full((20, 30), FREE, np.int8)
    grid[0, :] = OCCUPIED
    return OccupancyMap(grid=grid, resolution_m=0.1, origin=(-1.0, -1.0, 0.0))


def publisher(path: Path | None, **settings: object) -> ViewPublisher:
    return ViewPublisher(ViewSettings(**settings), mcap_path=path, verb="test",  # type: ignore[arg-type]
                         clock=ScriptedClock(), wall_clock=lambda: WALL0_S)


def drive(pub: ViewPublisher, ticks: int) -> list[float]:
    occupancy = small_map()
    pub.occupancy(occupancy, occupancy.inflate(0.2), MONO0_S)
    pub.route([(0.0, 0.0, "a"), (1.0, 0.5, "b")], 0.5, MONO0_S)
    pub.planned_path([(0.0, 0.0), (0.5, 0.2), (1.0, 0.5)], MONO0_S)
    times = []
    for i in range(ticks):
        t_s = MONO0_S + 0.1 * (i + 1)
        times.append(t_s)
        pub.pose("estimate", 0.05 * i, 0.0, 0.01 * i, t_s)
        pub.pose("truth", 0.05 * i, 0.02, 0.01 * i, t_s)
        pub.pose("odometry", 0.05 * i, 0.0, 0.0, t_s)
        pub.pose("belief", 0.05 * i, 0.01, 0.01 * i, t_s)
        pub.status(t_s, state="drive", waypoint=0, distance_m=1.0 - 0.01 * i, beacon_age_s=math.nan)
        pub.sample(0.05 * i, 0.0, t_s)
        assert pub.flush()  # the test paces the producer: nothing is dropped
    return times


def test_every_channel_with_foxglove_schemas_counts_and_stamps(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with publisher(path) as pub:
        times = drive(pub, 20)
        pub.camera(np.zeros((48, 64, 3), np.uint8), times[-1])
        pub.log_event({"event": "nav.test", "level": "info", "visit": 1}, MONO0_S + 5.0)
    rec = read_recording(path)
    assert rec.complete
    assert set(rec.channels) == set(TOPICS)
    assert {t: c.schema_name for t, c in rec.channels.items()} == SCHEMAS
    assert rec.channels["/status"].message_encoding == "json"
    assert rec.metadata["huskyloc.clock"] == {"wall_minus_mono_ns": str(OFFSET_NS)}
    expected_ns = [round(t * 1e9) + OFFSET_NS for t in times]
    for kind in ("estimate", "belief", "truth", "odometry"):
        assert [m.log_time_ns for m in rec.messages[f"/pose/{kind}"]] == expected_ns
    estimate = rec.messages["/pose/estimate"][7].fields
    assert estimate["pose"]["position"]["x"] == pytest.approx(0.35)
    assert rec.messages["/pose/odometry"][0].fields["frame_id"] == "odom"
    # /tf: base_link→camera once, then map→base_link per estimate (the primary pose)
    tf = [m.fields for m in rec.messages["/tf"]]
    assert (tf[0]["parent_frame_id"], tf[0]["child_frame_id"]) == ("base_link", "camera")
    assert [(f["parent_frame_id"], f["child_frame_id"]) for f in tf[1:]] == [("map", "base_link")] * 20
    assert rec.count("/map") == rec.count("/map/inflated") == 1
    status = [m.fields for m in rec.messages["/status"]]
    assert len(status) == 20 and status[0]["beacon_age_s"] is None and status[0]["verb"] == "test"
    assert rec.messages["/camera/image"][0].fields["format"] == "jpeg"
    assert rec.messages["/log"][0].log_time_ns == round((MONO0_S + 5.0) * 1e9) + OFFSET_NS
    # the driven paths and the samples: every point appears once in the segments (plus repeats of joints)
    driven = [e for m in rec.messages["/scene/driven"] for e in m.fields["entities"]]
    def points(prefix: str) -> set[tuple[float, float]]:
        return {(p["x"], p["y"]) for e in driven if e["id"].startswith(prefix) for line in e["lines"]
                for p in line["points"]}

    assert points("driven_true/") == {(0.05 * i, 0.02) for i in range(20)}  # the same doubles, through protobuf
    assert points("driven_estimated/") == {(0.05 * i, 0.01) for i in range(20)}
    samples = [s for m in rec.messages["/scene/samples"] for e in m.fields["entities"] for s in e["spheres"]]
    assert len(samples) == 20
    route = rec.messages["/scene/route"][0].fields["entities"]
    assert [e["id"] for e in route] == ["waypoints", "route"]
    assert [t["text"] for t in route[0]["texts"]] == ["a", "b"]


def test_inert_without_server_or_recording() -> None:
    pub = ViewPublisher.disabled()
    assert not pub.active
    pub.pose("estimate", 0, 0, 0, 1.0)
    pub.camera(np.zeros((4, 4, 3), np.uint8), 1.0)
    pub.close()
    assert pub.stats["queued"] == 0


def test_record_off_writes_nothing(tmp_path: Path) -> None:
    pub = publisher(tmp_path / "run.mcap", record=False)
    assert not pub.active
    pub.close()
    assert not (tmp_path / "run.mcap").exists()


def test_unknown_pose_kind_is_a_programming_error(tmp_path: Path) -> None:
    with publisher(tmp_path / "r.mcap") as pub, pytest.raises(ValueError, match="pose kind"):
        pub.pose("beacon", 0, 0, 0, 1.0)


def test_a_full_queue_drops_and_counts_and_never_blocks(tmp_path: Path) -> None:
    """A flood far faster than the publisher thread: every call returns, and what did not fit
    is counted, not queued (the queue and the frames waiting in it stay bounded)."""
    calls = 20_000
    with publisher(tmp_path / "flood.mcap", queue_size=16) as pub:
        big = np.zeros((480, 640, 3), np.uint8)
        for i in range(calls):
            pub.pose("estimate", 0.001 * i, 0.0, 0.0, MONO0_S + 1e-3 * i)
            assert pub._queue.qsize() <= 16
        for i in range(50):  # frames far apart in time: only the in-flight bound limits them
            pub.camera(big, MONO0_S + 10.0 * i)
            assert pub._frames_in_flight <= MAX_FRAMES_IN_FLIGHT
        stats = dict(pub.stats)
    assert stats["dropped_queue_full"] > 0
    assert stats["queued"] + stats["dropped_queue_full"] + stats["dropped_frames_in_flight"] == calls + 50
    rec = read_recording(tmp_path / "flood.mcap")
    assert rec.count("/pose/estimate") + stats["dropped_queue_full"] <= calls + 50


def test_camera_rate_is_bounded_by_the_frames_own_times(tmp_path: Path) -> None:
    with publisher(tmp_path / "cam.mcap", camera_max_hz=2.0) as pub:
        for i in range(40):  # 10 fps for 4 s
            pub.camera(np.full((24, 32, 3), i, np.uint8), MONO0_S + 0.1 * i)
            assert pub.flush()
    rec = read_recording(tmp_path / "cam.mcap")
    assert rec.count("/camera/image") == 8
    assert pub.stats["skipped_camera_rate"] == 32


def test_structlog_events_reach_the_log_channel_and_pass_on_unchanged(tmp_path: Path) -> None:
    seen: list[dict] = []

    def capture(logger: object, name: str, event: dict) -> str:
        seen.append(dict(event))
        return "x"

    structlog.configure(processors=[structlog.processors.add_log_level, capture],
                        logger_factory=structlog.ReturnLoggerFactory())
    try:
        with publisher(tmp_path / "log.mcap") as pub:
            with forward_logs(pub):
                structlog.get_logger("huskyloc.test").warning("view.test_event", answer=42)
            structlog.get_logger("huskyloc.test").info("after")
    finally:
        structlog.reset_defaults()
    assert [e for e in seen if e["event"] == "view.test_event"] == [
        {"event": "view.test_event", "answer": 42, "level": "warning"}]
    rec = read_recording(tmp_path / "log.mcap")
    messages = [m.fields["message"] for m in rec.messages["/log"]]
    assert "view.test_event answer=42" in messages
    assert not any(m.startswith("after") for m in messages)


def test_publisher_thread_does_not_forward_its_own_log_events(tmp_path: Path) -> None:
    with publisher(tmp_path / "own.mcap") as pub:
        assert pub._thread is not None and pub._thread is not threading.current_thread()
        queued = pub.stats["queued"]
        pub.log_event({"event": "from the caller"})
        assert pub.stats["queued"] == queued + 1


def test_a_port_in_use_is_one_clear_error_and_leaves_a_finished_recording(tmp_path: Path) -> None:
    import socket

    from huskyloc.errors import HuskylocError

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(HuskylocError, match=f"cannot serve on 127.0.0.1:{port}"):
            publisher(tmp_path / "r.mcap", enabled=True, port=port)
    assert read_recording(tmp_path / "r.mcap").complete


def test_an_existing_recording_is_not_overwritten_unless_asked(tmp_path: Path) -> None:
    from huskyloc.errors import HuskylocError

    (tmp_path / "r.mcap").write_bytes(b"old")
    with pytest.raises(HuskylocError, match="cannot write"):
        publisher(tmp_path / "r.mcap")
    assert (tmp_path / "r.mcap").read_bytes() == b"old"
