"""The pose link between ``huskyloc sim devices`` and a sim camera in another process
(drivers/sim/pose_link.py): datagram format, interpolation, gaps and silence, socket-path
ownership, and a follow camera that renders exactly the publisher's pose and times out rather
than render a stale one. Both worlds here run in real time, as the link requires."""

from __future__ import annotations

import math
import os
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import DeviceTimeoutError
from drivers.sim.devices import SimCamera
from drivers.sim.pose_link import (
    LinkedPose,
    PoseFollower,
    PosePublisher,
    decode_pose,
    encode_pose,
    wall_minus_sim_s,
)
from drivers.sim.spec import parse_world
from drivers.sim.world import SimWorld, WorldOptions, open_world
from helpers import ScriptedClock, wait_until
from huskyloc.cli import main
from huskyloc.config import load_config
from huskyloc.errors import ConfigError

ROOM = {
    "name": "room",
    "outline": [[0, 0], [10, 0], [10, 6], [0, 6]],
    "materials": {"red": {"rgb": [0.9, 0.05, 0.05]}, "blue": {"rgb": [0.05, 0.1, 0.9]}},
    "objects": [{"type": "box", "name": "crate", "center": [8.0, 3.0], "size": [0.6, 0.6, 1.0], "material": "red"},
                {"type": "box", "name": "chest", "center": [2.0, 5.0], "size": [0.8, 0.6, 1.0], "material": "blue"}],
    "robot": {"start": [2.0, 3.0, 0.0]},
}
SIZE = {"width": 48, "height": 36}


@pytest.fixture
def link_dir() -> Iterator[Path]:
    # not tmp_path: a Unix socket path must stay under 108 bytes
    with tempfile.TemporaryDirectory(prefix="hlp-") as d:
        yield Path(d)


def _world(name: str = "room") -> SimWorld:
    return open_world(parse_world({**ROOM, "name": name}, f"<{name}>"), WorldOptions(realtime_factor=1.0))


def _send(path: Path, *poses: LinkedPose, world: str = "room") -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        for pose in poses:
            sock.sendto(encode_pose(pose, world), os.fsencode(path))


def test_datagram_round_trip_and_garbage() -> None:
    pose = LinkedPose(12.5, 1.25, -3.5, 0.75)
    assert decode_pose(encode_pose(pose, "cabin")) == (pose, "cabin")
    assert decode_pose(b"nonsense") is None
    assert decode_pose(b"XXXX" + encode_pose(pose, "cabin")[4:]) is None
    assert decode_pose(encode_pose(LinkedPose(math.nan, 0.0, 0.0, 0.0), "cabin")) is None


def test_follower_interpolates_and_refuses_gaps_and_unknown_times(link_dir: Path) -> None:
    path = link_dir / "pose"
    with PoseFollower(path, world="room", max_gap_s=0.1) as follower:
        _send(path, LinkedPose(10.0, 1.0, 2.0, 3.0), LinkedPose(10.02, 1.2, 2.0, -3.1),
              LinkedPose(10.5, 5.0, 5.0, 0.0))
        _send(path, LinkedPose(10.6, 9.0, 9.0, 0.0), world="other")  # another room's robot
        assert wait_until(lambda: follower.received == 3 and follower.rejected == 1, 10.0)
        mid = follower.pose_at(10.01, timeout_s=0.0)
        assert mid is not None
        assert (mid.x_m, mid.y_m) == pytest.approx((1.1, 2.0))
        # across ±pi the short way round: 3.0 -> -3.1 passes through pi
        assert abs(math.remainder(mid.yaw_rad - (3.0 + (2 * math.pi - 6.1) / 2), 2 * math.pi)) < 1e-9
        assert follower.pose_at(10.02, timeout_s=0.0) == LinkedPose(10.02, 1.2, 2.0, -3.1)
        assert follower.pose_at(10.3, timeout_s=0.0) is None  # 0.48 s between steps: not interpolated
        assert follower.pose_at(9.9, timeout_s=0.0) is None  # before anything received
        assert follower.pose_at(10.6, timeout_s=0.05) is None  # nothing came after 10.5 (silence)
    assert not path.exists()


def test_socket_path_ownership(link_dir: Path) -> None:
    path = link_dir / "pose"
    with pytest.raises(ValueError, match="does not exist"):
        PoseFollower(link_dir / "missing" / "pose")
    path.write_text("not a socket")
    with pytest.raises(ValueError, match="not a socket"):
        PoseFollower(path)
    path.unlink()
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    stale.bind(os.fsencode(path))
    stale.close()  # a camera that died: its socket file stays
    with PoseFollower(path) as follower:
        with pytest.raises(ValueError, match="already following"):
            PoseFollower(path)
        _send(path, LinkedPose(1.0, 0.0, 0.0, 0.0))
        assert wait_until(lambda: follower.received == 1, 10.0)


def test_follow_camera_renders_the_publishers_pose(link_dir: Path) -> None:
    path = link_dir / "pose"
    with _world() as robot_world, _world() as camera_world:
        publisher = PosePublisher(robot_world, path)
        camera = SimCamera(camera_world, fps=30.0, follow=PoseFollower(path, world="room"), **SIZE)
        try:
            offset_s = wall_minus_sim_s(camera_world.clock)
            start = camera.read(timeout_s=10.0)
            assert np.array_equal(start.image_bgr, camera_world.render(2.0, 3.0, 0.0, **SIZE))
            robot_world.set_pose(5.0, 2.0, 2.0)  # only the publisher's robot moves
            follower = camera.follow
            assert follower is not None
            assert wait_until(lambda: (p := follower.newest()) is not None and p.x_m == 5.0, 10.0)
            moved = follower.newest()
            assert moved is not None
            moved_t_s = moved.t_mono_s  # every step from here on is at the new pose
            frame = camera.read(timeout_s=10.0)
            while frame.t_mono_s + offset_s < moved_t_s:  # frames from before the move came first
                frame = camera.read(timeout_s=10.0)
            expected = camera_world.render(5.0, 2.0, 2.0, **SIZE)
            assert np.array_equal(frame.image_bgr, expected)
            assert not np.array_equal(expected, start.image_bgr)
            assert camera_world.ground_truth().x_m == 2.0  # its own robot never moved

            publisher.close()  # the link goes silent: no more frames, not the last view again
            closed_t_s = follower.newest().t_mono_s  # type: ignore[union-attr]
            with pytest.raises(DeviceTimeoutError):
                for _ in range(5):  # a frame from before the silence may still be due
                    frame = camera.read(timeout_s=0.3)
                    assert frame.t_mono_s + offset_s <= closed_t_s
        finally:
            camera.close()
            publisher.close()


def test_follow_camera_without_a_publisher_times_out(link_dir: Path) -> None:
    with _world() as world:
        camera = SimCamera(world, follow=PoseFollower(link_dir / "pose", world="room"), **SIZE)
        try:
            with pytest.raises(DeviceTimeoutError):
                camera.read(timeout_s=0.3)
        finally:
            camera.close()


def test_follow_needs_a_real_time_world(link_dir: Path) -> None:
    world = open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=0))
    with world, PoseFollower(link_dir / "pose") as follower:
        with pytest.raises(ValueError, match="real-time"):
            SimCamera(world, follow=follower)
        with pytest.raises(ValueError, match="real-time"):
            PosePublisher(world, link_dir / "out")


def test_config_key_is_validated() -> None:
    assert load_config(None, ["camera.sim_follow=/tmp/sim/pose"]).camera.sim_follow == "/tmp/sim/pose"
    for override, why in [("camera.sim_follow=/" + "a" * 120, "too long"),
                          ("camera.sim_follow=3", "string")]:
        with pytest.raises(ConfigError, match=why) as info:
            load_config(None, [override])
        assert info.value.key_path == "camera.sim_follow"
    with pytest.raises(ConfigError, match="only the sim camera"):
        load_config(None, ["camera.sim_follow=/tmp/sim/pose", "camera.backend=v4l2"])


def test_capture_with_a_missing_link_dir_exits_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = "/tmp/hlp-no-such-dir-for-sure/pose"
    assert main(["capture", "--mode", "random-walk", "--samples", "1", "--out", str(tmp_path / "ds"),
                 "--set", f"camera.sim_follow={missing}"]) == 2
    err = capsys.readouterr().err
    assert "camera.sim_follow" in err and "does not exist" in err
    assert not (tmp_path / "ds" / "poses.csv").exists()


def test_a_polled_frame_whose_pose_is_not_in_yet_is_read_once_it_is(link_dir: Path) -> None:
    # on a scripted wall clock: a poll (timeout 0) comes before the publisher's step for the
    # frame's time; the frame is not lost, the next poll in the same frame period reads it
    wall = ScriptedClock(1000.0)
    world = open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=1.0, wall_clock=wall))
    path = link_dir / "pose"
    with world, PoseFollower(path, world="room", wall=wall) as follower:
        camera = SimCamera(world, fps=10.0, follow=follower, **SIZE)
        offset_s = wall_minus_sim_s(world.clock, wall)
        wall.now_s += 0.02  # 20 ms into a frame period of 100 ms
        t_frame_s = math.floor(world.clock.monotonic() / 0.1 + 1e-9) * 0.1
        with pytest.raises(DeviceTimeoutError):
            camera.read(timeout_s=0.0)
        _send(path, LinkedPose(t_frame_s + offset_s - 0.01, 4.0, 2.0, 1.0),
              LinkedPose(t_frame_s + offset_s + 0.01, 4.0, 2.0, 1.0))
        assert wait_until(lambda: follower.received == 2, 10.0)
        frame = camera.read(timeout_s=0.0)
        assert frame.t_mono_s == pytest.approx(t_frame_s)
        assert np.array_equal(frame.image_bgr, world.render(4.0, 2.0, 1.0, **SIZE))
        assert camera.frames_dropped == 0
        camera.close()
