"""drivers.timeseries: the one buffer of stamped readings (interpolation, gap, holes, hold,
order and bounds), over poses and angles as the beacon pose source uses it."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.geometry import Pose2D, angle_diff, interpolate_angle, interpolate_pose
from drivers.timeseries import Reading, TimeSeries

PROPS = settings(max_examples=100, deadline=None, derandomize=True)


def poses(max_gap_s: float = 0.25, **kwargs: object) -> TimeSeries[Pose2D]:
    return TimeSeries(interpolate_pose, max_gap_s=max_gap_s, **kwargs)  # type: ignore[arg-type]


def angles(max_gap_s: float = 0.25, **kwargs: object) -> TimeSeries[float]:
    return TimeSeries(interpolate_angle, max_gap_s=max_gap_s, hold_s=max_gap_s, ordered=True,
                      **kwargs)  # type: ignore[arg-type]


# -- poses: bracketed only, holes, re-delivery -------------------------------------------------
def test_interpolates_between_bracketing_readings() -> None:
    buffer = poses()
    buffer.add(1.0, Pose2D(0.0, 0.0, math.radians(170), 1.0))
    buffer.add(1.1, Pose2D(1.0, 2.0, math.radians(-170), 1.1))
    result = buffer.at(1.025)
    assert result is not None
    pose, gap_s = result
    assert (pose.x_m, pose.y_m, pose.t_mono_s) == pytest.approx((0.25, 0.5, 1.025))
    assert math.degrees(pose.yaw_rad) == pytest.approx(175.0)
    assert gap_s == pytest.approx(0.1)


def test_exact_hit_has_zero_gap() -> None:
    buffer = poses()
    buffer.add(1.0, Pose2D(3.0, 4.0, 0.0, 1.0))
    assert buffer.at(1.0) == (Pose2D(3.0, 4.0, 0.0, 1.0), 0.0)


def test_refuses_wide_gaps_outside_and_holes() -> None:
    buffer = poses()
    buffer.add(1.0, Pose2D(0.0, 0.0, 0.0))
    buffer.add(1.3, Pose2D(1.0, 0.0, 0.0))  # 0.3 s apart > 0.25
    assert buffer.at(1.1) is None
    assert buffer.at(0.9) is None  # before the first reading
    assert buffer.at(1.4) is None  # not yet bracketed (hold_s = 0)
    buffer.add(1.4, None)  # an invalid fix
    buffer.add(1.5, Pose2D(2.0, 0.0, 0.0))
    assert buffer.at(1.35) is None and buffer.at(1.45) is None
    assert buffer.at(1.4) is None
    latest = buffer.latest_valid()
    assert latest is not None and latest.t_mono_s == 1.5
    assert buffer.newest() == Reading(1.5, Pose2D(2.0, 0.0, 0.0))
    buffer.add(1.6, None)
    assert buffer.newest() == Reading(1.6, None) and buffer.latest_valid() == latest


def test_accepts_out_of_order_readings_replaces_repeats_and_forgets_old_ones() -> None:
    buffer = poses(history_s=1.0)
    buffer.add(1.2, Pose2D(2.0, 0.0, 0.0))
    buffer.add(1.0, Pose2D(0.0, 0.0, 0.0))
    buffer.add(1.1, Pose2D(9.0, 0.0, 0.0))
    buffer.add(1.1, Pose2D(1.0, 0.0, 0.0))  # a re-delivered reading replaces
    assert len(buffer) == 3
    result = buffer.at(1.15)
    assert result is not None and result[0].x_m == pytest.approx(1.5)
    buffer.add(5.0, Pose2D(0.0, 0.0, 0.0))
    assert len(buffer) == 1 and buffer.at(1.15) is None


# -- a sensor stream: in order, held just past its ends, bounded by count ----------------------
def test_ordered_stream_drops_late_and_repeated_readings() -> None:
    buffer = angles()
    assert buffer.add(1.0, 0.1) and buffer.add(1.1, 0.2)
    assert not buffer.add(1.1, 0.9) and not buffer.add(1.05, 0.9)
    assert buffer.at(1.1) == (0.2, 0.0)
    assert len(buffer) == 2


def test_ordered_stream_holds_the_nearest_reading_within_the_gap() -> None:
    buffer = angles(max_gap_s=0.25)
    buffer.add(1.0, 0.1)
    buffer.add(1.2, -0.3)
    assert buffer.at(1.45) == pytest.approx((-0.3, 0.25))  # 0.25 s past the end: held
    assert buffer.at(1.46) is None
    assert buffer.at(0.8) == pytest.approx((0.1, 0.2))  # before the start, within the gap
    assert buffer.at(0.7) is None
    found = buffer.at(1.1)
    assert found is not None and found[0] == pytest.approx(-0.1)


def test_max_len_keeps_the_newest() -> None:
    buffer: TimeSeries[float] = TimeSeries(lambda a, b, f: a + f * (b - a), max_gap_s=0.25, hold_s=0.25,
                                           history_s=None, max_len=3, ordered=True)
    for i in range(10):
        buffer.add(float(i) * 0.1, float(i))
    assert len(buffer) == 3
    assert buffer.at(0.6) == pytest.approx((7.0, 0.1))  # 0.7 is the oldest kept: held from there
    assert buffer.at(0.4) is None  # 0.6 would have bracketed it, but it was dropped
    assert buffer.at(0.75) == pytest.approx((7.5, 0.1))


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="max_gap_s"):
        poses(max_gap_s=0.0)
    with pytest.raises(ValueError, match="hold_s"):
        poses(hold_s=-1.0)
    with pytest.raises(ValueError, match="max_len"):
        poses(max_len=1)


@PROPS
@given(st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(-math.pi, math.pi)), min_size=2, max_size=30),
       st.floats(0.0, 10.0))
def test_an_answer_lies_between_its_bracketing_readings(readings: list[tuple[float, float]], t: float) -> None:
    buffer: TimeSeries[float] = TimeSeries(interpolate_angle, max_gap_s=1.0, history_s=None)
    for t_s, angle in readings:
        buffer.add(t_s, angle)
    found = buffer.at(t)
    kept = sorted({t_s: a for t_s, a in readings}.items())  # a repeated time keeps the last value
    before = [(t_s, a) for t_s, a in kept if t_s <= t]
    after = [(t_s, a) for t_s, a in kept if t_s >= t]
    if not before or not after or after[0][0] - before[-1][0] > 1.0:
        assert found is None
        return
    assert found is not None
    (t0, a0), (t1, a1) = before[-1], after[0]
    assert found[1] == pytest.approx(t1 - t0)
    span = abs(angle_diff(a1, a0))
    assert abs(angle_diff(found[0], a0)) <= span + 1e-9 and abs(angle_diff(a1, found[0])) <= span + 1e-9
