"""The distance-or-angle sample trigger."""

from __future__ import annotations

import itertools
import math

import pytest

from drivers.geometry import Pose2D
from huskyloc.capture.trigger import MotionTrigger


def test_first_pose_always_triggers() -> None:
    assert MotionTrigger(0.10, 10.0).check(Pose2D(0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("pose", "fires"),
    [
        (Pose2D(0.099, 0.0, 0.0), False),
        (Pose2D(0.101, 0.0, 0.0), True),
        (Pose2D(0.07, 0.07, 0.0), False),  # 0.099 m diagonally
        (Pose2D(0.0, 0.0, math.radians(9.9)), False),
        (Pose2D(0.0, 0.0, math.radians(10.1)), True),
        (Pose2D(0.0, 0.0, math.radians(-10.1)), True),
    ],
)
def test_thresholds(pose: Pose2D, fires: bool) -> None:
    trigger = MotionTrigger(0.10, 10.0)
    trigger.mark(Pose2D(0.0, 0.0, 0.0))
    assert trigger.check(pose) is fires


def test_angle_wraps_across_pi() -> None:
    trigger = MotionTrigger(0.10, 10.0)
    trigger.mark(Pose2D(0.0, 0.0, math.radians(175)))
    assert not trigger.check(Pose2D(0.0, 0.0, math.radians(-176)))  # 9 degrees away
    assert trigger.check(Pose2D(0.0, 0.0, math.radians(-174)))


def test_reference_moves_only_when_marked() -> None:
    trigger = MotionTrigger(0.10, 10.0)
    trigger.mark(Pose2D(0.0, 0.0, 0.0))
    assert trigger.check(Pose2D(0.2, 0.0, 0.0))
    # not marked (the sample could not be stored): the next frame must fire again
    assert trigger.check(Pose2D(0.21, 0.0, 0.0))
    trigger.mark(Pose2D(0.21, 0.0, 0.0))
    assert not trigger.check(Pose2D(0.25, 0.0, 0.0))


def test_every_consecutive_sample_is_far_enough_apart() -> None:
    trigger = MotionTrigger(0.10, 10.0)
    taken: list[Pose2D] = []
    for i in range(2000):  # a wiggly path sampled at 30 fps
        t = i / 30.0
        pose = Pose2D(0.3 * t, 0.5 * math.sin(t), math.sin(2.0 * t))
        if trigger.check(pose):
            trigger.mark(pose)
            taken.append(pose)
    assert len(taken) > 100
    for a, b in itertools.pairwise(taken):
        assert a.distance_to(b) > 0.10 or a.turn_to(b) > math.radians(10.0)


def test_bad_thresholds() -> None:
    with pytest.raises(ValueError):
        MotionTrigger(0.0, 10.0)
