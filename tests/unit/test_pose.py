"""Pose source: frames, offsets, heading sources, interpolation and the gap rule."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.contracts import Base, Beacon
from drivers.types import BaseStatus, BeaconFix, ImuSample, Odometry
from huskyloc.config import PoseConfig
from huskyloc.pose import (
    OdometryAnchor,
    Pose2D,
    PoseBuffer,
    PoseSource,
    angle_diff,
    interpolate_angle,
    wrap_angle,
    yaw_from_quaternion,
)


def fix(t: float, x: float, y: float, heading: float | None = 0.0, valid: bool = True,
        address: int = 7) -> BeaconFix:
    return BeaconFix(x, y, 0.0, heading, valid, address, None, t)


# -- angles ---------------------------------------------------------------------------------
@given(st.floats(-50.0, 50.0))
def test_wrap_angle_range(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.isclose(math.cos(wrapped), math.cos(angle), abs_tol=1e-9)
    assert math.isclose(math.sin(wrapped), math.sin(angle), abs_tol=1e-9)


def test_wrap_angle_pi_is_positive() -> None:
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(math.pi) == pytest.approx(math.pi)


def test_interpolation_takes_the_short_arc_across_pi() -> None:
    a, b = math.radians(170), math.radians(-170)
    assert math.degrees(interpolate_angle(a, b, 0.5)) == pytest.approx(180.0)
    assert math.degrees(interpolate_angle(a, b, 0.25)) == pytest.approx(175.0)
    assert math.degrees(angle_diff(b, a)) == pytest.approx(20.0)


@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(0.0, 1.0))
def test_interpolation_stays_between(a: float, b: float, f: float) -> None:
    mid = interpolate_angle(a, b, f)
    span = abs(angle_diff(b, a))
    assert abs(angle_diff(mid, a)) <= span + 1e-9
    assert abs(angle_diff(b, mid)) <= span + 1e-9


def test_yaw_from_quaternion() -> None:
    half = math.radians(30) / 2
    assert yaw_from_quaternion((math.cos(half), 0.0, 0.0, math.sin(half))) == pytest.approx(math.radians(30))
    assert yaw_from_quaternion((1.0, 0.0, 0.0, 0.0)) == 0.0


def test_pose_offset_rotates_with_yaw() -> None:
    pose = Pose2D(1.0, 2.0, math.pi / 2)
    moved = pose.offset(0.5, 0.0)
    assert (moved.x_m, moved.y_m) == pytest.approx((1.0, 2.5))
    assert pose.offset(0.0, 0.5).x_m == pytest.approx(0.5)


# -- the buffer -------------------------------------------------------------------------------
def test_buffer_interpolates_between_bracketing_fixes() -> None:
    buffer = PoseBuffer(max_pose_gap_s=0.25)
    buffer.add(1.0, Pose2D(0.0, 0.0, math.radians(170)))
    buffer.add(1.1, Pose2D(1.0, 2.0, math.radians(-170)))
    result = buffer.pose_at(1.025)
    assert result is not None
    pose, gap_s = result
    assert (pose.x_m, pose.y_m) == pytest.approx((0.25, 0.5))
    assert math.degrees(pose.yaw_rad) == pytest.approx(175.0)
    assert gap_s == pytest.approx(0.1)


def test_buffer_exact_hit_has_zero_gap() -> None:
    buffer = PoseBuffer(max_pose_gap_s=0.25)
    buffer.add(1.0, Pose2D(3.0, 4.0, 0.0))
    assert buffer.pose_at(1.0) == (Pose2D(3.0, 4.0, 0.0), 0.0)


def test_buffer_refuses_wide_gaps_outside_and_holes() -> None:
    buffer = PoseBuffer(max_pose_gap_s=0.25)
    buffer.add(1.0, Pose2D(0.0, 0.0, 0.0))
    buffer.add(1.3, Pose2D(1.0, 0.0, 0.0))  # 0.3 s apart > 0.25
    assert buffer.pose_at(1.1) is None
    assert buffer.pose_at(0.9) is None  # before the first fix
    assert buffer.pose_at(1.4) is None  # not yet bracketed
    buffer.add(1.4, None)  # an invalid fix
    buffer.add(1.5, Pose2D(2.0, 0.0, 0.0))
    assert buffer.pose_at(1.35) is None and buffer.pose_at(1.45) is None
    assert buffer.pose_at(1.4) is None
    assert buffer.latest_valid() is not None and buffer.latest_valid().t_mono_s == 1.5  # type: ignore[union-attr]


def test_buffer_accepts_out_of_order_fixes_and_forgets_old_ones() -> None:
    buffer = PoseBuffer(max_pose_gap_s=0.25, history_s=1.0)
    buffer.add(1.2, Pose2D(2.0, 0.0, 0.0))
    buffer.add(1.0, Pose2D(0.0, 0.0, 0.0))
    buffer.add(1.1, Pose2D(1.0, 0.0, 0.0))
    result = buffer.pose_at(1.15)
    assert result is not None and result[0].x_m == pytest.approx(1.5)
    buffer.add(5.0, Pose2D(0.0, 0.0, 0.0))
    assert len(buffer) == 1 and buffer.pose_at(1.15) is None


# -- the source: frames and heading sources ----------------------------------------------------
def test_map_transform_and_beacon_offset() -> None:
    config = PoseConfig(map_from_beacon=(1.0, 2.0, math.pi / 2), beacon_offset_m=(0.2, 0.0))
    source = PoseSource(config)
    source.feed([fix(1.0, 1.0, 0.0, heading=0.0)])
    latest = source.latest()
    assert latest is not None and latest.pose is not None
    # beacon (1, 0) -> map (1, 3); heading 0 + 90 deg; base centre 0.2 m behind the beacon
    assert latest.pose.yaw_rad == pytest.approx(math.pi / 2)
    assert (latest.pose.x_m, latest.pose.y_m) == pytest.approx((1.0, 2.8))


def test_heading_offset_and_missing_heading() -> None:
    source = PoseSource(PoseConfig(heading_offset_deg=-90.0))
    source.feed([fix(1.0, 0.0, 0.0, heading=math.radians(100)), fix(1.1, 0.0, 0.0, heading=None)])
    assert source.pose_at(1.0) is not None
    assert math.degrees(source.pose_at(1.0)[0].yaw_rad) == pytest.approx(10.0)  # type: ignore[index]
    assert source.pose_at(1.05) is None  # the later fix has no heading: a hole
    assert source.fixes_rejected == 1


def test_invalid_fix_is_a_hole() -> None:
    source = PoseSource(PoseConfig())
    source.feed([fix(1.0, 0.0, 0.0), fix(1.05, 9.0, 9.0, valid=False), fix(1.1, 0.1, 0.0)])
    assert source.pose_at(1.02) is None and source.pose_at(1.08) is None


def test_imu_heading_is_interpolated_to_the_fix_time() -> None:
    source = PoseSource(PoseConfig(heading_source="imu", map_from_beacon=(0.0, 0.0, 0.1)))
    imu = [ImuSample(0, 0, 0, (1.0, 0.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0), 7, None, t, yaw_rad=yaw)
           for t, yaw in ((0.99, 0.2), (1.01, 0.4))]
    half = 0.3  # a quaternion-only sample (no yaw_rad): yaw 0.6
    imu.append(ImuSample(0, 0, 0, (math.cos(half), 0.0, 0.0, math.sin(half)), (0, 0, 0), (0, 0, 0),
                         7, None, 1.05))
    source.feed([*imu, fix(1.0, 0.0, 0.0, heading=None), fix(1.05, 0.0, 0.0, heading=None)])
    assert source.pose_at(1.0)[0].yaw_rad == pytest.approx(0.3 + 0.1)  # type: ignore[index]
    assert source.pose_at(1.05)[0].yaw_rad == pytest.approx(0.6 + 0.1)  # type: ignore[index]


def test_imu_heading_without_imu_gives_no_pose() -> None:
    source = PoseSource(PoseConfig(heading_source="imu"))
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
    source = PoseSource(PoseConfig(heading_source="odometry", odometry_anchor_min_baseline_m=0.5),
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
    source = PoseSource(config, base=base)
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
        PoseSource(PoseConfig(heading_source="odometry"))


def test_anchor_ignores_standing_still() -> None:
    anchor = OdometryAnchor(window_m=3.0, min_baseline_m=0.5)
    for _ in range(50):
        assert anchor.add((0.0, 0.0), (1.0, 1.0)) is None


class ListBeacon(Beacon):
    def _close(self) -> None:
        pass


def test_source_listens_to_the_beacon_and_filters_the_address() -> None:
    beacon = ListBeacon(address=7)
    source = PoseSource(PoseConfig(), beacon=beacon)
    beacon._publish(fix(1.0, 1.0, 1.0, address=7))
    beacon._publish(fix(1.1, 5.0, 5.0, address=9))  # another hedgehog
    beacon._publish(fix(1.2, 1.2, 1.0, address=7))
    assert source.update() == 2
    assert source.pose_at(1.1)[0].x_m == pytest.approx(1.1)  # type: ignore[index]
    assert source.newest_t() == 1.2
    source.close()
    beacon._publish(fix(1.3, 1.0, 1.0, address=7))
    assert source.update() == 0
