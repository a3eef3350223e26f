"""ReplayBeacon: a recorded run played back with its own timing on a scripted clock, and nav's
beacon pose path run on it against the recorded ground truth. (What every beacon promises is
``tests/contract/test_beacon_contract.py``.)"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import DeviceUnavailableError
from drivers.geometry import beacon_from_map
from drivers.marvelmind.codec import encode
from drivers.marvelmind.packets import Code, Position
from drivers.marvelmind.replay import (
    DEFAULT_REPLAY_ADDRESS,
    DatasetReplayBeacon,
    RecordedFix,
    ReplayBeacon,
)
from drivers.types import BeaconFix, ImuSample
from helpers import ScriptedClock
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.config import PoseConfig, load_config
from huskyloc.dataset import DatasetWriter, Sample
from huskyloc.devices import open_devices
from huskyloc.errors import ConfigError
from huskyloc.nav.pose_sources import BeaconPoseSource

RECORDED_T_S = [100.0, 100.1, 100.25, 100.3, 100.7, 101.0]
#: a mounting and a beacon frame unlike the identity, so a missed inverse cannot pass
POSE = PoseConfig(beacon_offset_m=(0.2, -0.1), map_from_beacon=(1.5, -0.5, 0.4), heading_offset_deg=10.0)


def clock() -> ScriptedClock:
    return ScriptedClock(5000.0, step_s=None)


def fixes(times_s: list[float]) -> list[RecordedFix]:
    return [RecordedFix(t_s, 0.1 * k, -0.2 * k, 0.3, 0.05 * k) for k, t_s in enumerate(times_s)]


class Heard:
    def __init__(self) -> None:
        self.fixes: list[BeaconFix] = []

    def __call__(self, item: BeaconFix | ImuSample) -> None:
        if isinstance(item, BeaconFix):
            self.fixes.append(item)


def track(k: int) -> tuple[float, float, float]:
    """The recorded base pose of row k: round a circle, heading along it."""
    return 2.0 + math.cos(0.1 * k), 3.0 + math.sin(0.1 * k), math.remainder(0.1 * k + math.pi / 2, math.tau)


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    root = tmp_path / "run"
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        for k in range(30):
            x_m, y_m, yaw_rad = track(k)
            writer.append(Sample(np.zeros((8, 8, 3), np.uint8), x_m=x_m, y_m=y_m, yaw_rad=yaw_rad,
                                 t_mono_s=200.0 + 0.0625 * k))
    return root


def test_fixes_keep_the_recorded_spacing_divided_by_speed() -> None:
    replay_clock = clock()
    heard = Heard()
    with ReplayBeacon(fixes(RECORDED_T_S), speed=2.0, clock=replay_clock, start=False) as beacon:
        beacon.add_listener(heard)
        while not beacon.finished:
            beacon.pump()
            replay_clock.advance(0.01)
    stamps = [f.t_mono_s for f in heard.fixes]
    assert stamps[0] == 5000.0  # stamped on our clock, when due
    assert np.diff(stamps) == pytest.approx(np.diff(RECORDED_T_S) / 2.0)
    assert [f.t_device_s for f in heard.fixes] == RECORDED_T_S  # the recorded time, for ground truth
    assert [f.x_m for f in heard.fixes] == pytest.approx([0.1 * k for k in range(6)])


def test_a_late_pump_publishes_every_due_fix_with_its_own_stamp() -> None:
    replay_clock = clock()
    heard = Heard()
    with ReplayBeacon(fixes(RECORDED_T_S), clock=replay_clock, start=False) as beacon:
        beacon.add_listener(heard)
        assert beacon.pump() == 1
        replay_clock.advance(0.32)  # busy: fixes 1, 2 and 3 fell due meanwhile
        assert beacon.pump() == 3
        assert [f.t_mono_s for f in heard.fixes] == pytest.approx([5000.0, 5000.1, 5000.25, 5000.3])
        newest = beacon.latest(1.0)
        assert newest is not None and newest.t_mono_s == pytest.approx(5000.3)


def test_the_end_of_a_recording_goes_stale_unless_looping() -> None:
    replay_clock = clock()
    with ReplayBeacon(fixes(RECORDED_T_S), speed=10.0, clock=replay_clock, start=False) as beacon:
        beacon.pump()  # playback starts
        replay_clock.advance(0.1)  # the whole recording at ten times its speed
        assert beacon.latest(0.5) is not None and beacon.finished
        replay_clock.advance(0.6)
        assert beacon.latest(0.5) is None  # silent, as a beacon that stopped: never the old fix
    replay_clock = clock()
    with ReplayBeacon(fixes(RECORDED_T_S), speed=10.0, loop=True, clock=replay_clock, start=False) as beacon:
        beacon.pump()
        replay_clock.advance(10.0)
        fix = beacon.latest(0.5)
        assert fix is not None and not beacon.finished and beacon.fixes_published > 6 * 10


def test_a_closed_replay_publishes_nothing_and_has_no_latest_fix() -> None:
    replay_clock = clock()
    beacon = ReplayBeacon(fixes(RECORDED_T_S), clock=replay_clock, start=False)
    assert beacon.latest(1.0) is not None
    beacon.close()
    replay_clock.advance(1.0)
    assert beacon.pump() == 0 and beacon.latest(10.0) is None


def test_bad_arguments_are_refused_before_playing(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="speed must be > 0"):
        ReplayBeacon(fixes(RECORDED_T_S), speed=0.0, start=False)
    with pytest.raises(DeviceUnavailableError, match="no fixes"):
        ReplayBeacon([], start=False)
    with pytest.raises(DeviceUnavailableError, match=r"cannot read poses\.csv"):
        DatasetReplayBeacon(tmp_path / "nothing", start=False)
    with pytest.raises(DeviceUnavailableError, match="cannot read"):
        ReplayBeacon.from_capture(tmp_path / "nothing.bin", start=False)


def test_beacon_from_map_is_what_the_pose_source_inverts() -> None:
    x_m, y_m, heading_rad = beacon_from_map(2.0, 1.0, 0.3, mount_offset_m=POSE.beacon_offset_m,
                                            map_from_beacon=POSE.map_from_beacon,
                                            heading_offset_rad=math.radians(POSE.heading_offset_deg))
    poses = BeaconPoses(POSE)
    poses.feed([BeaconFix(x_m, y_m, 0.0, heading_rad, True, 5, None, 10.0)])
    pose = poses.latest()
    assert pose is not None
    assert (pose.x_m, pose.y_m, pose.yaw_rad) == pytest.approx((2.0, 1.0, 0.3), abs=1e-9)


def test_a_capture_replays_its_position_frames(tmp_path: Path) -> None:
    capture = tmp_path / "mm.bin"
    frames = [encode(Position(Code.POSITION_RT, 9, 1.0 + 0.01 * k, 2.0, 0.3, flags=0, orientation=0x1000 | 900,
                              timestamp=1_700_000_000_000 + 50 * k, latency_ms=0)) for k in range(5)]
    capture.write_bytes(b"\x00\x01noise" + b"".join(frames))
    replay_clock = clock()
    heard = Heard()
    with ReplayBeacon.from_capture(capture, clock=replay_clock, start=False) as beacon:
        beacon.add_listener(heard)
        while not beacon.finished:
            beacon.pump()
            replay_clock.advance(0.01)
    assert [f.x_m for f in heard.fixes] == pytest.approx([1.0, 1.01, 1.02, 1.03, 1.04])
    assert all(f.address == 9 and f.heading_rad == pytest.approx(math.pi / 2) for f in heard.fixes)
    assert np.diff([f.t_mono_s for f in heard.fixes]) == pytest.approx([0.05] * 4, abs=1e-6)  # Unix ms as float s


def test_nav_beacon_pose_path_recovers_the_recorded_ground_truth(dataset: Path) -> None:
    """Nav's pose path (beacon -> BeaconPoses -> BeaconPoseSource) on a recorded run, with the
    mounting and frame of ``POSE``: every estimate is the recorded pose of the fix behind it,
    and a time between two fixes interpolates between their recorded poses."""
    replay_clock = clock()
    recorded = {200.0 + 0.0625 * k: track(k) for k in range(30)}
    beacon = DatasetReplayBeacon(dataset, mount_offset_m=POSE.beacon_offset_m,
                                       map_from_beacon=POSE.map_from_beacon,
                                       heading_offset_deg=POSE.heading_offset_deg, clock=replay_clock, start=False)
    heard = Heard()
    beacon.add_listener(heard)
    poses = BeaconPoses(POSE, beacon=beacon)
    source = BeaconPoseSource(poses)
    checked = 0
    with beacon:
        while not beacon.finished:
            beacon.pump()
            poses.update()
            estimate = source.estimate(not_before_s=0.0)
            if heard.fixes:
                assert estimate is not None
                truth = recorded[min(recorded, key=lambda t: abs(t - (heard.fixes[-1].t_device_s or 0.0)))]
                assert (estimate.x_m, estimate.y_m, estimate.yaw_rad) == pytest.approx(truth, abs=1e-6)
                assert estimate.pose.t_mono_s == heard.fixes[-1].t_mono_s
                checked += 1
            replay_clock.advance(0.02)
    assert len(heard.fixes) == 30 and checked > 30
    between = poses.pose_at((heard.fixes[10].t_mono_s + heard.fixes[11].t_mono_s) / 2)
    assert between is not None
    (x10, y10, _), (x11, y11, _) = track(10), track(11)
    assert (between[0].x_m, between[0].y_m) == pytest.approx(((x10 + x11) / 2, (y10 + y11) / 2), abs=1e-6)
    assert all(f.address == DEFAULT_REPLAY_ADDRESS for f in heard.fixes)


def test_config_builds_the_replay_beacon(dataset: Path) -> None:
    config = load_config(None, ["beacon.backend=replay", f"beacon.replay_dataset={dataset}",
                                "beacon.replay_loop=true", "pose.beacon_offset_m=[0.2, -0.1]"])
    with open_devices(config, base=False, camera=False) as devices:
        beacon = devices.beacon
        assert isinstance(beacon, DatasetReplayBeacon) and beacon.loop and len(beacon.fixes) == 30
        x_m, y_m, _ = beacon_from_map(*track(0), mount_offset_m=(0.2, -0.1))
        assert (beacon.fixes[0].x_m, beacon.fixes[0].y_m) == pytest.approx((x_m, y_m))
    assert beacon.closed


def test_config_refuses_a_replay_without_a_dataset_or_speed() -> None:
    no_dataset = load_config(None, ["beacon.backend=replay"])
    with pytest.raises(ConfigError, match=r"beacon\.replay_dataset"), \
            open_devices(no_dataset, base=False, camera=False):
        pass  # refused before any device opens
    with pytest.raises(ConfigError, match=r"beacon\.replay_speed"):
        load_config(None, ["beacon.backend=replay", "beacon.replay_dataset=run", "beacon.replay_speed=0"])

