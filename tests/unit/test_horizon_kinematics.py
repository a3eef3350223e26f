"""Skid-steer kinematics and encoder odometry (pure logic)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.geometry import Pose2D, wrap_angle
from drivers.husky.horizon_messages import Encoders
from drivers.husky.kinematics import (
    WheelSpeeds,
    body_to_wheels,
    clamp_body,
    effective_track_m,
    integrate_odometry,
    saturate_wheels,
    slew_toward,
    wheels_to_body,
)
from drivers.husky.odometry import EncoderOdometry, travel_step_mm

PROPS = settings(max_examples=200, deadline=None, derandomize=True)
finite = st.floats(-10.0, 10.0, allow_nan=False)
track = st.floats(0.2, 2.0)
multiplier = st.floats(0.5, 3.0)


@PROPS
@given(finite, finite, track, multiplier)
def test_body_wheels_round_trip(linear: float, angular: float, track_m: float, mult: float) -> None:
    wheels = body_to_wheels(linear, angular, track_m, mult)
    back_linear, back_angular = wheels_to_body(wheels.left_mps, wheels.right_mps, track_m, mult)
    assert back_linear == pytest.approx(linear, abs=1e-9)
    assert back_angular == pytest.approx(angular, abs=1e-9)


def test_turn_direction_and_effective_track() -> None:
    wheels = body_to_wheels(0.0, 1.0, 0.555, 1.875)
    assert wheels.right_mps > 0 > wheels.left_mps  # counter-clockwise: right side forward
    assert wheels.right_mps == pytest.approx(0.555 * 1.875 / 2)
    assert effective_track_m(0.555, 1.875) == pytest.approx(1.040625)
    with pytest.raises(ValueError):
        effective_track_m(0.0, 1.0)


@PROPS
@given(finite, finite, st.floats(0.0, 3.0))
def test_saturation_keeps_ratio_and_bound(left: float, right: float, limit: float) -> None:
    out = saturate_wheels(WheelSpeeds(left, right), limit)
    assert max(abs(out.left_mps), abs(out.right_mps)) <= limit + 1e-12 or (out == WheelSpeeds(left, right))
    assert max(abs(out.left_mps), abs(out.right_mps)) <= max(limit, max(abs(left), abs(right))) + 1e-12
    # same curvature: left/right ratio preserved (cross-multiplication avoids dividing by 0)
    assert out.left_mps * right == pytest.approx(out.right_mps * left, abs=1e-9)
    if max(abs(left), abs(right)) <= limit:
        assert out == WheelSpeeds(left, right)


def test_saturation_example_and_non_finite() -> None:
    assert saturate_wheels(WheelSpeeds(2.0, 1.0), 1.0) == WheelSpeeds(1.0, 0.5)
    assert saturate_wheels(WheelSpeeds(math.nan, 1.0), 1.0) == WheelSpeeds(0.0, 0.0)
    assert clamp_body(5.0, -9.0, 1.0, 2.0) == (1.0, -2.0)
    assert clamp_body(math.inf, math.nan, 1.0, 2.0) == (0.0, 0.0)
    assert slew_toward(0.0, 1.0, 0.25) == 0.25 and slew_toward(1.0, 0.0, 2.0) == 0.0


def test_integrate_straight_and_spin() -> None:
    pose = integrate_odometry(Pose2D(0.0, 0.0, math.pi / 2), 1.0, 1.0, 0.5)
    assert (pose.x_m, pose.y_m, pose.yaw_rad) == pytest.approx((0.0, 1.0, math.pi / 2), abs=1e-12)
    spin = integrate_odometry(Pose2D(), -0.25, 0.25, 0.5)
    assert (spin.x_m, spin.y_m, spin.yaw_rad) == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)


@PROPS
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.integers(1, 50))
def test_arc_in_many_steps_equals_one_step(left: float, right: float, steps: int) -> None:
    one = integrate_odometry(Pose2D(0.3, -0.2, 0.4), left, right, 0.555, 1.875)
    many = Pose2D(0.3, -0.2, 0.4)
    for _ in range(steps):
        many = integrate_odometry(many, left / steps, right / steps, 0.555, 1.875)
    assert (many.x_m, many.y_m) == pytest.approx((one.x_m, one.y_m), abs=1e-9)
    assert wrap_angle(many.yaw_rad - one.yaw_rad) == pytest.approx(0.0, abs=1e-9)


def test_full_circle_closes() -> None:
    track_m = 0.5
    circumference_inner = 2 * math.pi * 0.75
    circumference_outer = 2 * math.pi * 1.25  # radius 1 m around the centre
    pose = Pose2D()
    for _ in range(100):
        pose = integrate_odometry(pose, circumference_inner / 100, circumference_outer / 100, track_m)
    assert (pose.x_m, pose.y_m) == pytest.approx((0.0, 0.0), abs=1e-9)


def enc(left_mm: int, right_mm: int, speed_mmps: int = 0) -> Encoders:
    return Encoders((left_mm, right_mm), (speed_mmps, speed_mmps))


def test_travel_step_across_the_i32_wrap() -> None:
    assert travel_step_mm(2**31 - 10, -(2**31) + 5) == 15
    assert travel_step_mm(-(2**31) + 5, 2**31 - 10) == -15
    assert travel_step_mm(100, 40) == -60


def test_odometry_origin_rollover_and_jump_guard() -> None:
    odom = EncoderOdometry(0.5, 1.0, jump_guard_m=0.165, max_speed_mps=1.0)
    assert odom.odometry().t_mono_s == -math.inf
    odom.update(enc(2**31 - 10, 2**31 - 10, 500), 1.00)  # first reading: origin, not motion
    assert odom.odometry().x_m == 0.0 and odom.odometry().linear_mps == 0.5
    odom.update(enc(-(2**31) + 10, -(2**31) + 10), 1.02)  # +20 mm across the wrap
    assert odom.odometry().x_m == pytest.approx(0.020)
    odom.update(enc(-(2**31) + 10 + 900, -(2**31) + 10), 1.04)  # 0.9 m in 20 ms: a glitch
    assert odom.jumps == 1 and odom.odometry().x_m == pytest.approx(0.020)
    odom.update(enc(-(2**31) + 10 + 920, -(2**31) + 30), 1.06)  # continues from the new reference
    assert odom.odometry().x_m == pytest.approx(0.040) and odom.odometry().t_mono_s == 1.06


def test_odometry_accepts_plausible_travel_after_a_gap() -> None:
    odom = EncoderOdometry(0.5, 1.0, jump_guard_m=0.165, max_speed_mps=1.0)
    odom.update(enc(0, 0), 1.0)
    odom.update(enc(400, 400), 1.5)  # 0.4 m in 0.5 s: possible at 1 m/s
    assert odom.jumps == 0 and odom.odometry().x_m == pytest.approx(0.4)
    odom.update(enc(0, 0), 1.52)  # MCU restarted and counts from zero: rejected
    assert odom.jumps == 1 and odom.odometry().x_m == pytest.approx(0.4)
