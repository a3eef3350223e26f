"""drivers.geometry: the one pose type, angle arithmetic and arc step (DESIGN.md §4: (−π, π])."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.geometry import (
    Pose2D,
    angle_diff,
    distance_m,
    heading_to,
    integrate_arc,
    interpolate_angle,
    interpolate_pose,
    propagate,
    relative_motion,
    wrap_angle,
)

PROPS = settings(max_examples=200, deadline=None, derandomize=True)
angles = st.floats(-100.0, 100.0, allow_nan=False)
unit = st.floats(0.0, 1.0)


# -- angles ---------------------------------------------------------------------------------
@PROPS
@given(angles)
def test_wrap_angle_range_and_equivalence(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


@PROPS
@given(angles)
def test_wrap_angle_agrees_with_the_replaced_algorithms(angle: float) -> None:
    # the atan2 (sim) and fmod (pose source) wraps it replaced differ from it only in the last
    # bits; their results are the same heading
    by_atan2 = math.atan2(math.sin(angle), math.cos(angle))
    by_fmod = math.fmod(angle + math.pi, math.tau)
    by_fmod = (by_fmod + math.tau if by_fmod <= 0.0 else by_fmod) - math.pi
    for other in (by_atan2, by_fmod):
        assert abs(angle_diff(wrap_angle(angle), other)) < 1e-9


def test_wrap_angle_half_turn_is_plus_pi() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == math.pi
    assert wrap_angle(-3 * math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_angle_diff_takes_the_short_way_across_pi() -> None:
    assert math.degrees(angle_diff(math.radians(-170), math.radians(170))) == pytest.approx(20.0)
    assert math.degrees(angle_diff(math.radians(170), math.radians(-170))) == pytest.approx(-20.0)


def test_interpolation_takes_the_short_arc_across_pi() -> None:
    a, b = math.radians(170), math.radians(-170)
    assert math.degrees(interpolate_angle(a, b, 0.5)) == pytest.approx(180.0)
    assert math.degrees(interpolate_angle(a, b, 0.25)) == pytest.approx(175.0)
    assert interpolate_angle(a, b, 0.0) == a


@PROPS
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), unit)
def test_interpolation_stays_between(a: float, b: float, f: float) -> None:
    mid = interpolate_angle(a, b, f)
    span = abs(angle_diff(b, a))
    assert abs(angle_diff(mid, a)) <= span + 1e-9
    assert abs(angle_diff(b, mid)) <= span + 1e-9


def test_heading_and_distance() -> None:
    assert heading_to(0.0, 0.0, 0.0, 1.0) == pytest.approx(math.pi / 2)
    assert heading_to(0.0, 0.0, -1.0, 0.0) == math.pi  # atan2's +π, kept in (−π, π]
    assert distance_m(1.0, 1.0, 4.0, 5.0) == pytest.approx(5.0)


# -- the pose -------------------------------------------------------------------------------
def test_pose_defaults_and_offset_keep_the_stamp() -> None:
    assert Pose2D() == Pose2D(0.0, 0.0, 0.0, 0.0)
    pose = Pose2D(1.0, 2.0, math.pi / 2, t_mono_s=7.5)
    moved = pose.offset(0.5, 0.0)
    assert (moved.x_m, moved.y_m, moved.t_mono_s) == pytest.approx((1.0, 2.5, 7.5))
    assert pose.offset(0.0, 0.5).x_m == pytest.approx(0.5)
    assert pose.distance_to(Pose2D(4.0, 6.0, 0.0)) == pytest.approx(5.0)
    assert pose.turn_to(Pose2D(0.0, 0.0, -math.pi / 2)) == pytest.approx(math.pi)


@PROPS
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi), st.floats(-5, 5), st.floats(-5, 5),
       st.floats(-math.pi, math.pi), unit)
def test_interpolate_pose_is_linear_in_position_and_time(x0: float, y0: float, a0: float, x1: float, y1: float,
                                                          a1: float, f: float) -> None:
    a, b = Pose2D(x0, y0, a0, 10.0), Pose2D(x1, y1, a1, 10.5)
    mid = interpolate_pose(a, b, f)
    assert (mid.x_m, mid.y_m, mid.t_mono_s) == pytest.approx((x0 + f * (x1 - x0), y0 + f * (y1 - y0), 10.0 + 0.5 * f),
                                                             abs=1e-9)
    assert mid.yaw_rad == interpolate_angle(a0, a1, f)


@PROPS
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi), st.floats(-5, 5), st.floats(-5, 5),
       st.floats(-math.pi, math.pi))
def test_relative_motion_then_propagate_returns_to_the_end(x0: float, y0: float, a0: float, x1: float, y1: float,
                                                           a1: float) -> None:
    start, end = Pose2D(x0, y0, a0), Pose2D(x1, y1, a1)
    moved = propagate(start, relative_motion(start, end), 3.0)
    assert (moved.x_m, moved.y_m, moved.t_mono_s) == pytest.approx((x1, y1, 3.0), abs=1e-9)
    assert abs(angle_diff(moved.yaw_rad, a1)) < 1e-9


# -- the arc step ---------------------------------------------------------------------------
def test_arc_straight_quarter_circle_and_spin() -> None:
    straight = integrate_arc(Pose2D(0.0, 0.0, math.pi / 2, 1.0), 1.0, 0.0)
    assert (straight.x_m, straight.y_m, straight.yaw_rad, straight.t_mono_s) == pytest.approx(
        (0.0, 1.0, math.pi / 2, 1.0), abs=1e-12)
    quarter = integrate_arc(Pose2D(), math.pi / 2, math.pi / 2, t_mono_s=2.0)  # radius 1 m, left
    assert (quarter.x_m, quarter.y_m, quarter.yaw_rad, quarter.t_mono_s) == pytest.approx(
        (1.0, 1.0, math.pi / 2, 2.0), abs=1e-12)
    spin = integrate_arc(Pose2D(), 0.0, 1.0)
    assert (spin.x_m, spin.y_m, spin.yaw_rad) == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)


@PROPS
@given(st.floats(-2.0, 2.0), st.floats(-3.0, 3.0), st.integers(1, 50))
def test_arc_in_many_steps_equals_one_step(distance: float, dyaw: float, steps: int) -> None:
    one = integrate_arc(Pose2D(0.3, -0.2, 0.4), distance, dyaw)
    many = Pose2D(0.3, -0.2, 0.4)
    for _ in range(steps):
        many = integrate_arc(many, distance / steps, dyaw / steps)
    # the arc formula divides by the turn: just above the straight-line switch it loses ~1e-7 m
    # per metre to cancellation (sin(a + d) - sin(a) for d ~ 1e-9), which bounds the agreement
    assert (many.x_m, many.y_m) == pytest.approx((one.x_m, one.y_m), abs=1e-6)
    assert abs(angle_diff(many.yaw_rad, one.yaw_rad)) < 1e-9


@PROPS
@given(st.floats(-2.0, 2.0), st.floats(-math.pi, math.pi))
def test_arc_is_continuous_at_the_straight_line_switch(distance: float, yaw: float) -> None:
    # just under and just over the switch from the straight-line limit to the arc formula
    below = integrate_arc(Pose2D(0.0, 0.0, yaw), distance, 0.9e-9)
    above = integrate_arc(Pose2D(0.0, 0.0, yaw), distance, 1.1e-9)
    assert (below.x_m, below.y_m) == pytest.approx((above.x_m, above.y_m), abs=1e-6)  # see above
