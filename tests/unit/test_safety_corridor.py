"""The one map rule for translation (huskyloc.safety.corridor), pinned on a room with a box and
checked through both of its callers: capture's MapGuard (a command's stopping segment) and
nav's Navigator (a step of Algorithm 1). The cases where the two old rules differed are here:
sliding along a wall inside the band (nav allowed it), passing a corner closer than the start
(capture allowed it) and dipping one cell into the band from its edge (nav allowed it)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from drivers.geometry import Pose2D, heading_to
from huskyloc.nav.algorithm import Navigator, NavParams
from huskyloc.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from huskyloc.safety import MapGuard, StepCorridor

CLEARANCE_M = 0.3


def room() -> OccupancyMap:
    """4 x 4 m at 5 cm: walls 0.1 m thick round the edge, a box at x, y in [2.5, 3.0], an
    unknown patch at x in [0.5, 1.0], y in [3.0, 3.5]."""
    grid = np.full((80, 80), FREE, dtype=np.int8)
    grid[:2, :] = grid[-2:, :] = OCCUPIED
    grid[:, :2] = grid[:, -2:] = OCCUPIED
    grid[20:30, 50:60] = OCCUPIED
    grid[10:20, 10:20] = UNKNOWN
    return OccupancyMap(grid=grid, resolution_m=0.05)


#: (start, end, allowed, why)
CASES = [
    ((1.0, 1.0), (1.8, 1.6), True, "open floor"),
    ((2.0, 2.35), (3.5, 2.35), False, "passes under the box 0.15 m off (needs 0.3)"),
    ((2.0, 1.0), (2.0, 4.5), False, "leaves the map"),
    ((0.75, 2.5), (0.75, 3.25), False, "into the unknown patch"),
    ((0.42, 1.0), (0.37, 2.0), False, "from the band's edge one cell into it"),
    ((0.25, 2.0), (0.8, 2.0), True, "inside the band (0.15 m from the wall): backs away"),
    ((0.25, 2.0), (0.15, 2.4), False, "inside the band: approaches the wall"),
    ((0.25, 2.0), (0.25, 2.5), False, "inside the band: slides along the wall"),
    ((2.3, 2.75), (2.5, 1.8), False, "inside the band: ends further but passes the box's corner closer"),
    ((2.3, 2.75), (1.6, 2.75), True, "inside the band: straight away from the box"),
]
IDS = [case[3] for case in CASES]


@pytest.mark.parametrize(("start", "end", "allowed", "why"), CASES, ids=IDS)
def test_the_rule(start: tuple[float, float], end: tuple[float, float], allowed: bool, why: str) -> None:
    assert StepCorridor(room(), CLEARANCE_M).segment_free(*start, *end) is allowed


@pytest.mark.parametrize(("start", "end", "allowed", "why"), CASES, ids=IDS)
def test_capture_guard_applies_it_to_the_stopping_segment(start: tuple[float, float], end: tuple[float, float],
                                                         allowed: bool, why: str) -> None:
    # no reaction time and no margin: the stopping segment is v^2 / 2a, here the case's step
    accel_mps2 = 1.0
    guard = MapGuard(room(), CLEARANCE_M, accel_mps2=accel_mps2, reaction_s=0.0, margin_m=0.0)
    length_m = math.dist(start, end)
    speed_mps = math.sqrt(2.0 * accel_mps2 * length_m)
    forward = Pose2D(*start, heading_to(*start, *end))
    assert guard.allows(forward, speed_mps) is allowed
    backward = Pose2D(*start, heading_to(*end, *start))  # the same segment, reversing
    assert guard.allows(backward, -speed_mps) is allowed
    assert guard.allows(forward, 0.0)  # standing (turning in place) is never refused


@pytest.mark.parametrize(("start", "end", "allowed", "why"), CASES, ids=IDS)
def test_nav_applies_it_to_each_step(start: tuple[float, float], end: tuple[float, float], allowed: bool,
                                     why: str) -> None:
    base: Any = None  # the step check reads only the map: no base is driven here
    navigator = Navigator(base, base, base, NavParams(), step_checker=StepCorridor(room(), CLEARANCE_M))
    pose = Pose2D(*start, heading_to(*start, *end))
    assert navigator._step_blocked(pose, math.dist(start, end)) is not allowed  # type: ignore[arg-type]


def test_free_run_stops_at_the_inflated_map() -> None:
    corridor = StepCorridor(room(), CLEARANCE_M)
    # from x = 1 towards the box's inflated face at x = 2.5 - 0.3
    run_m = corridor.free_run_m(Pose2D(1.0, 2.6, 0.0), 0.0, 5.0)
    assert 2.2 - 1.0 - 0.05 <= run_m <= 2.2 - 1.0
    assert corridor.free_run_m(Pose2D(1.0, 1.0, 0.0), 0.0, 0.5) == 0.5
    assert corridor.is_free(1.0, 1.0) and not corridor.is_free(0.25, 2.0)


def test_clearance_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="clearance_m"):
        StepCorridor(room(), -0.1)
