"""The beacon pose source: frames, offsets, heading sources, holes and the gap rule (the buffer
itself: test_timeseries.py; angles and poses: test_geometry.py)."""

from __future__ import annotations

import math

import pytest

from drivers.contracts import Base, Beacon
from drivers.types import BaseStatus, BeaconFix, ImuSample, Odometry
from huskyloc.beacon_pose import BeaconPoses, OdometryAnchor, yaw_from_quaternion
from huskyloc.config import PoseConfig


def fix(t: float, x: float, y: float, heading: float | None = 0.0, valid: bool = True,
        address: int = 7) -> BeaconFix:
    return BeaconFix(x, y, 0.0, heading, valid, address, None, t)


def test_yaw_from_quaternion() -> None:
    half = math.radians(30) / 2
    assert yaw_from_quaternion((math.cos(half), 0.0, 0.0, math.sin(half))) == pytest.approx(math.radians(30))
    assert yaw_from_quaternion((1.0, 0.0, 0.0, 0.0)) == 0.0


# -- the source: frames and heading sources ----------------------------------------------------
def test_map_transform_and_beacon_offset() -> None:
    config = PoseConfig(map_from_beacon=(1.0, 2.0, math.pi / 2), beacon_offset_m=(0.2, 0.0))
    source = BeaconPoses(config)
    source.feed([fix(1.0, 1.0, 0.0, heading=0.0)])
    latest = source.latest()
    assert latest is not None
    # beacon (1, 0) -> map (1, 3); heading 0 + 90 deg; base centre 0.2 m behind the beacon
    assert latest.yaw_rad == pytest.approx(math.pi / 2)
    assert (latest.x_m, latest.y_m) == pytest.approx((1.0, 2.8))
    assert latest.t_mono_s == 1.0  # stamped with the fix's time


def test_heading_offset_and_missing_heading() -> None:
    source = BeaconPoses(PoseConfig(heading_offset_deg=-90.0))
    source.feed([fix(1.0, 0.0, 0.0, heading=math.radians(100)), fix(1.1, 0.0, 0.0, heading=None)])
    assert source.pose_at(1.0) is not None
    assert math.degrees(source.pose_at(1.0)[0].yaw_rad) == pytest.approx(10.0)  # type: ignore[index]
    assert source.pose_at(1.05) is None  # the later fix has no heading: a hole
    assert source.fixes_rejected == 1


def test_invalid_fix_is_a_hole() -> None:
    source = BeaconPoses(PoseConfig())
    source.feed([fix(1.0, 0.0, 0.0), fix(1.05, 9.0, 9.0, valid=False), fix(1.1, 0.1, 0.0)])
    assert source.pose_at(1.02) is None and source.pose_at(1.08) is None


def test_imu_heading_is_interpolated_to_the_fix_time() -> None:
    source = BeaconPoses(PoseConfig(heading_source="imu", map_from_beacon=(0.0, 0.0, 0.1)))
    imu = [ImuSample(0, 0, 0, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0), 7, None, t, yaw_rad=yaw)
           for t, yaw in ((0.99, 0.2), (1.01, 0.4))]
    half = 0.3  # a quaternion-only sample (no yaw_rad): yaw 0.6
    imu.append(ImuSample(0, 0, 0, (math.cos(half), 0.0, 0.0, math.sin(half)), (0, 0, 0), (0, 0, 0),
                         7, None, 1.05))
    source.feed([*imu, fix(1.0, 0.0, 0.0, heading=None), fix(1.05, 0.0, 0.0, heading=None)])
    assert source.pose_at(1.0)[0].yaw_rad == pytest.approx(0.3 + 0.1)  # type: ignore[index]
    assert source.pose_at(1.05)[0].yaw_rad == pytest.approx(0.6 + 0.1)  # type: ignore[index]


def test_imu_heading_without_imu_gives_no_pose() -> None:
    source = BeaconPoses(PoseConfig(heading_source="imu"))
    source.feed([fix(1.0, 0.0, 0.0)])
    assert source.latest() is None


class OdomBase(Base):
    """A base whose odometry the test scripts (the pose source only reads it)."""

    def __init__(self) -> None:
        super().__init__()
        self.reading = Odometry(0.0, 0.0, 0.0, 0.0)

    def odometry(self) -> Odometry:
        return self.reading

    def status(self) -> BaseStatus:
        return BaseStatus(connected=True)

    def _close(self) -> None:
        pass


def test_odometry_heading_is_anchored_to_the_beacon_track() -> None:
    # the odom frame is rotated by -40 deg from the map: odom yaw 0 is map yaw 40 deg
    rotation = math.radians(40)
    base = OdomBase()
    source = BeaconPoses(PoseConfig(heading_source="odometry", odometry_anchor_min_baseline_m=0.5),
                        base=base)
    poses = []
    for i in range(40):  # drive 2 m along odom +x, curving a little
        t = i * 0.05
        ox, oy, oyaw = 0.05 * i, 0.002 * i * i, 0.004 * i
        base.reading = Odometry(ox, oy, oyaw, t)
        mx, my = math.cos(rotation) * ox - math.sin(rotation) * oy, math.sin(rotation) * ox + math.cos(rotation) * oy
        source.on_packet(fix(t, mx, my, heading=None))
        source.update()
        poses.append(source.pose_at(t))
    assert poses[0] is None  # not anchored before the track has a baseline
    last = poses[-1]
    assert last is not None
    assert math.degrees(last[0].yaw_rad) == pytest.approx(math.degrees(rotation + 0.004 * 39), abs=0.01)


def test_initial_yaw_anchors_odometry_until_the_track_does() -> None:
    base = OdomBase()
    config = PoseConfig(heading_source="odometry", initial_yaw_deg=90.0)
    source = BeaconPoses(config, base=base)
    base.reading = Odometry(0.0, 0.0, math.radians(10), 0.0)  # odometry starts at 10 degrees
    source.on_packet(fix(0.0, 2.0, 3.0, heading=None))
    source.update()
    first = source.pose_at(0.0)
    assert first is not None and math.degrees(first[0].yaw_rad) == pytest.approx(90.0)
    base.reading = Odometry(0.0, 0.0, math.radians(30), 0.1)  # turned 20 degrees on the spot
    source.on_packet(fix(0.1, 2.0, 3.0, heading=None))
    source.update()
    assert math.degrees(source.pose_at(0.1)[0].yaw_rad) == pytest.approx(110.0)  # type: ignore[index]


def test_odometry_source_needs_a_base() -> None:
    with pytest.raises(ValueError, match="needs a base"):
        BeaconPoses(PoseConfig(heading_source="odometry"))


def test_anchor_ignores_standing_still() -> None:
    anchor = OdometryAnchor(window_m=3.0, min_baseline_m=0.5)
    for _ in range(50):
        assert anchor.add((0.0, 0.0), (1.0, 1.0)) is None


class ListBeacon(Beacon):
    def _close(self) -> None:
        pass


def test_source_listens_to_the_beacon_and_filters_the_address() -> None:
    beacon = ListBeacon(address=7)
    source = BeaconPoses(PoseConfig(), beacon=beacon)
    beacon._publish(fix(1.0, 1.0, 1.0, address=7))
    beacon._publish(fix(1.1, 5.0, 5.0, address=9))  # another hedgehog
    beacon._publish(fix(1.2, 1.2, 1.0, address=7))
    assert source.update() == 2
    assert source.pose_at(1.1)[0].x_m == pytest.approx(1.1)  # type: ignore[index]
    assert source.newest_t() == 1.2
    source.close()
    beacon._publish(fix(1.3, 1.0, 1.0, address=7))
    assert source.update() == 0
