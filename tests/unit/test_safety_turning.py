"""The rotation rule (huskyloc/safety/turning.py) and the navigator's use of it (DESIGN.md §8.4).

Maps are built cell by cell at 5 cm; the robot is the Husky A200's 0.99 x 0.67 m rectangle.
Distances in the assertions keep a cell or more from any boundary, so nothing depends on the
last bit of a float.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from structlog.testing import capture_logs

from drivers.geometry import Pose2D
from helpers import ScriptedClock
from helpers.bases import UnicycleBase
from huskyloc.config import load_config
from huskyloc.errors import SafetyStopError
from huskyloc.nav.algorithm import Navigator, NavParams, SourceHooks, WaypointResult
from huskyloc.nav.daemon import turn_check
from huskyloc.nav.recovery import RecoveryParams
from huskyloc.nav.types import PoseEstimate, Waypoint
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.safety import StepCorridor, TurnCheck

RES_M = 0.05
LENGTH_M, WIDTH_M = 0.99, 0.67
MARGIN_M = 0.035  # nav.step_clearance_m 0.37 beyond half the width
CLEARANCE_M = 0.5 * WIDTH_M + MARGIN_M


def room(size_m: float = 5.0, *, discs: tuple[tuple[float, float, float], ...] = (),
         south_wall_y_m: float | None = None) -> OccupancyMap:
    """A square room with walls one cell thick on its border, round obstacles (x, y, r) and
    optionally a wall whose northern face is at ``south_wall_y_m``."""
    n = round(size_m / RES_M)
    grid = np.full((n, n), FREE, dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    occupancy = OccupancyMap(grid=grid, resolution_m=RES_M, source="room")
    rows, cols = np.indices(grid.shape)
    xs, ys = occupancy.cell_to_world(rows, cols)
    for x_m, y_m, r_m in discs:
        grid[np.hypot(xs - x_m, ys - y_m) <= r_m] = OCCUPIED
    if south_wall_y_m is not None:
        grid[ys < south_wall_y_m] = OCCUPIED
    return occupancy


def check(occupancy: OccupancyMap) -> TurnCheck:
    return TurnCheck(occupancy, length_m=LENGTH_M, width_m=WIDTH_M, margin_m=MARGIN_M)


def body_hits(occupancy: OccupancyMap, poses: list[tuple[float, float, float]]) -> int:
    """Poses at which an occupied cell centre lies under the (ungrown) rectangle."""
    rows, cols = np.nonzero(occupancy.grid != FREE)
    cx, cy = occupancy.cell_to_world(rows, cols)
    hits = 0
    for x_m, y_m, yaw in poses:
        dx, dy = cx - x_m, cy - y_m
        forward = dx * math.cos(yaw) + dy * math.sin(yaw)
        lateral = -dx * math.sin(yaw) + dy * math.cos(yaw)
        hits += bool(np.any((np.abs(forward) <= LENGTH_M / 2) & (np.abs(lateral) <= WIDTH_M / 2)))
    return hits


def test_any_turn_is_free_in_the_open() -> None:
    turns = check(room())
    for turn_deg in (-180, -90, -5, 0, 5, 90, 180):
        assert turns.turn_free(2.5, 2.5, 0.3, math.radians(turn_deg))


def test_beside_a_wall_a_small_correction_is_free_and_a_large_turn_either_way_is_not() -> None:
    # heading east, the wall's face 0.42 m to the south: a straight step fits (0.37 m needed),
    # but a corner swings out to 0.65 m as the robot turns
    turns = check(room(south_wall_y_m=2.0))
    x_m, y_m = 2.5, 2.42
    assert StepCorridor(turns.occupancy, CLEARANCE_M).segment_free(x_m, y_m, x_m + 1.0, y_m)
    for turn_deg in (-2.0, 2.0):
        assert turns.turn_free(x_m, y_m, 0.0, math.radians(turn_deg))
    for turn_deg in (-30.0, 30.0, -90.0, 90.0, 180.0):
        assert not turns.turn_free(x_m, y_m, 0.0, math.radians(turn_deg)), turn_deg
    # a corner's reach (0.65 m) and a cell further from the wall, any turn is free again
    assert turns.turn_free(2.5, 2.0 + 0.65 + 2 * RES_M, 0.0, math.pi)


def test_the_turn_is_checked_in_its_own_direction() -> None:
    # a plant right-rear of a robot heading north: turning left swings the rear-right corner
    # into it, turning right swings it away
    turns = check(room(discs=((2.78, 1.75, 0.3),)))
    assert turns.turn_free(2.0, 2.0, math.pi / 2, math.radians(-30.0))
    assert not turns.turn_free(2.0, 2.0, math.pi / 2, math.radians(30.0))


def test_outside_the_map_counts_as_an_obstacle() -> None:
    n = round(5.0 / RES_M)
    open_grid = OccupancyMap(grid=np.full((n, n), FREE, dtype=np.int8), resolution_m=RES_M, source="no walls")
    turns = check(open_grid)
    assert turns.turn_free(2.5, 2.5, 0.0, math.pi)
    assert not turns.turn_free(2.5, 0.42, 0.0, math.radians(90.0))  # the map's edge 0.42 m away
    assert not turns.turn_free(-1.0, 2.5, 0.0, 0.1)  # off the map


def test_cells_within_the_margin_at_the_start_do_not_pin_the_robot() -> None:
    # the wall's face 0.35 m away: inside the grown rectangle (0.37) but not under the body
    # (0.335). Counting those cells would refuse even the turn that swings the body away.
    turns = check(room(south_wall_y_m=2.0))
    assert turns.turn_free(2.5, 2.35, 0.0, 0.0)


def test_daemon_grows_the_rectangle_by_the_steps_side_margin() -> None:
    config = load_config(None, ["nav.step_clearance_m=0.37"])
    turns = turn_check(config, room())
    assert turns.half_width_m == pytest.approx(CLEARANCE_M)
    assert turns.half_length_m == pytest.approx(LENGTH_M / 2 + MARGIN_M)


class Truth:
    name = "truth"

    def __init__(self, base: UnicycleBase, clock: ScriptedClock):
        self.base, self.clock = base, clock

    def estimate(self, not_before_s: float) -> PoseEstimate:
        return PoseEstimate(Pose2D(self.base.x_m, self.base.y_m, self.base.yaw_rad, self.clock.monotonic()), "truth")


def navigate(occupancy: OccupancyMap, start: tuple[float, float, float], goal: Waypoint, *,
             turns: TurnCheck | None) -> tuple[bool, UnicycleBase, list[dict[str, object]]]:
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, *start)
    nav = Navigator(base, Truth(base, clock), clock, NavParams(distance_tolerance_m=0.1, settle_s=0.1),
                    step_checker=StepCorridor(occupancy, CLEARANCE_M), turn_checker=turns)
    with capture_logs() as logs:
        result = nav.run([goal])
    return result.waypoints[0].reached, base, logs


# the living room's plant and the robot where the paper's mode stopped beside it in the cabin
PLANT = (2.78, 1.75, 0.3)
START = (2.0, 2.0, math.pi / 2)
GOAL = Waypoint(1.07, 3.17, "up-left")  # 1.5 m away, 38 deg to the left


def test_without_the_rule_the_turn_swings_a_corner_into_the_plant() -> None:
    occupancy = room(discs=(PLANT,))
    _, base, _ = navigate(occupancy, START, GOAL, turns=None)
    assert body_hits(occupancy, base.poses) > 0  # what the rule is for


def test_with_the_rule_the_robot_steps_on_until_it_can_turn_and_touches_nothing() -> None:
    occupancy = room(discs=(PLANT,))
    reached, base, logs = navigate(occupancy, START, GOAL, turns=check(occupancy))
    assert reached
    assert body_hits(occupancy, base.poses) == 0
    events = [e["event"] for e in logs]
    assert "nav.turn_refused" in events and "nav.move_off" in events


def corridor_room(*, room_width_m: float) -> OccupancyMap:
    """A 5 x 5 m map: a room ``room_width_m`` wide on the west (none: 0) and, east of it, a
    0.84 m wide dead-end corridor along y = 2.5 m to x = 3.5 m; everything else occupied."""
    n = round(5.0 / RES_M)
    grid = np.full((n, n), OCCUPIED, dtype=np.int8)
    occupancy = OccupancyMap(grid=grid, resolution_m=RES_M, source="corridor")
    rows, cols = np.indices(grid.shape)
    xs, ys = occupancy.cell_to_world(rows, cols)
    grid[(np.abs(ys - 2.5) < 0.42) & (xs > 0.5) & (xs < 3.5)] = FREE
    if room_width_m > 0.0:
        grid[(xs > 0.1) & (xs < 0.1 + room_width_m) & (ys > 0.1) & (ys < 4.9)] = FREE
    return occupancy


def drive_in(occupancy: OccupancyMap, start: tuple[float, float, float],
             goal: Waypoint) -> tuple[WaypointResult, UnicycleBase, list[dict[str, object]]]:
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, *start)
    nav = Navigator(base, Truth(base, clock), clock, NavParams(distance_tolerance_m=0.1, settle_s=0.1),
                    step_checker=StepCorridor(occupancy, CLEARANCE_M), turn_checker=check(occupancy))
    with capture_logs() as logs:
        result = nav.run([goal])
    return result.waypoints[0], base, logs


def test_no_room_to_turn_anywhere_gives_the_waypoint_up_and_touches_nothing() -> None:
    # a closed corridor: a step fits, no turn does; the goal is behind the robot
    outcome, base, _ = drive_in(corridor_room(room_width_m=0.0), (2.5, 2.5, 0.0), Waypoint(1.0, 2.5, "behind"))
    assert not outcome.reached
    assert "no room to turn" in outcome.reason
    assert body_hits(corridor_room(room_width_m=0.0), base.poses) == 0


def test_a_robot_facing_a_dead_end_backs_out_until_it_can_turn() -> None:
    occupancy = corridor_room(room_width_m=1.9)
    outcome, base, logs = drive_in(occupancy, (2.2, 2.5, 0.0), Waypoint(1.0, 1.0, "room"))
    assert outcome.reached, outcome
    assert body_hits(occupancy, base.poses) == 0
    moves = [e["move_m"] for e in logs if e["event"] == "nav.move_off"]
    assert moves and float(str(moves[0])) < 0.0, logs


# -- the recovery's turn in place (huskyloc.nav.algorithm, "recovery when lost") -----------------
class LostOnce:
    """Says it is lost at the first estimate (standing at ``lost_at``, or the truth); every
    recovery view, and every estimate after it, is the truth."""

    name = "fused"

    def __init__(self, base: UnicycleBase, clock: ScriptedClock, lost_at: tuple[float, float] | None = None):
        self.base, self.clock, self.lost_at = base, clock, lost_at
        self.estimates = 0
        self.views = 0
        self.restarted = False

    def _truth(self, source: str) -> PoseEstimate:
        return PoseEstimate(Pose2D(self.base.x_m, self.base.y_m, self.base.yaw_rad, self.clock.monotonic()), source)

    def estimate(self, not_before_s: float) -> PoseEstimate:
        self.estimates += 1
        truth = self._truth(self.name)
        if self.estimates == 1 and self.lost_at is not None:
            return PoseEstimate(Pose2D(*self.lost_at, truth.yaw_rad, truth.t_mono_s), self.name)
        return truth

    def lost_reason(self) -> str | None:
        return "scripted" if self.estimates == 1 and not self.restarted else None

    def observe(self, not_before_s: float) -> PoseEstimate:
        self.views += 1
        return self._truth("localiser")

    def reinitialise(self, estimate: PoseEstimate, odometry: object) -> PoseEstimate:
        self.restarted = True
        return PoseEstimate(estimate.pose, self.name)


def recover(occupancy: OccupancyMap, start: tuple[float, float, float], goal: Waypoint, *,
            turns: TurnCheck | None, lost_at: tuple[float, float] | None = None,
            ) -> tuple[Navigator, UnicycleBase, LostOnce, list[dict[str, object]]]:
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, *start)
    source = LostOnce(base, clock, lost_at)
    hooks = SourceHooks(recoverer=source, recovery=RecoveryParams(views=8, min_votes=4), is_free=occupancy.is_free)
    nav = Navigator(base, source, clock, NavParams(distance_tolerance_m=0.1, settle_s=0.1),
                    step_checker=StepCorridor(occupancy, CLEARANCE_M), turn_checker=turns, hooks=hooks)
    with capture_logs() as logs:
        nav.run([goal])
    return nav, base, source, logs


# lost facing north, its rear 0.06 m from a wall's face: a straight step fits, a turn does not
WALL_BEHIND = (2.5, 1.55, math.pi / 2)
NORTH = Waypoint(2.5, 3.5, "north")


def test_without_the_rule_the_recovery_turn_swings_into_the_wall() -> None:
    occupancy = room(south_wall_y_m=1.0)
    nav, base, source, _ = recover(occupancy, WALL_BEHIND, NORTH, turns=None)
    assert source.views == 8 and nav.result.recoveries[0]["recovered"]
    assert body_hits(occupancy, base.poses) > 0  # what the rule is for


def test_a_lost_robot_with_no_room_to_turn_moves_off_first_then_recovers_and_touches_nothing() -> None:
    occupancy = room(south_wall_y_m=1.0)
    nav, base, source, logs = recover(occupancy, WALL_BEHIND, NORTH, turns=check(occupancy))
    [record] = nav.result.recoveries
    assert record["recovered"] and source.views == 8
    assert 0.0 < float(record["move_off_m"]) <= 1.0  # ahead: behind is the wall
    assert nav.result.waypoints[0].reached
    assert body_hits(occupancy, base.poses) == 0
    assert any(e["event"] == "nav.move_off" and e["reason"] == "no room for the recovery turn" for e in logs)


def test_a_lost_robot_boxed_in_on_the_map_is_a_safety_stop_before_any_turn() -> None:
    occupancy = corridor_room(room_width_m=0.0)
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, 2.5, 2.5, 0.0)
    source = LostOnce(base, clock)
    hooks = SourceHooks(recoverer=source, recovery=RecoveryParams(), is_free=occupancy.is_free)
    nav = Navigator(base, source, clock, NavParams(), step_checker=StepCorridor(occupancy, CLEARANCE_M),
                    turn_checker=check(occupancy), hooks=hooks)
    stop = r"lost \(scripted\); no room on the map to turn in place at \(2\.50, 2\.50\)"
    with pytest.raises(SafetyStopError, match=stop):
        nav.run([Waypoint(3.0, 2.5)])
    assert base.current_command().is_zero and source.views == 0
    assert nav.result.recoveries[0]["recovered"] is False
    assert nav.result.stopped.startswith("safety stop: lost (scripted); no room")
    assert body_hits(occupancy, base.poses) == 0


def test_an_estimate_where_the_robot_cannot_stand_leaves_the_recovery_turn_unchecked() -> None:
    # the lost estimate inside the wall says nothing of the room around the robot: the turn is
    # made (watched by the contact detector on a real base), and said so in the log
    occupancy = room(south_wall_y_m=1.0)
    nav, _, source, logs = recover(occupancy, (2.5, 2.5, math.pi / 2), NORTH, turns=check(occupancy),
                                   lost_at=(2.5, 0.5))
    assert nav.result.recoveries[0]["recovered"] and source.views == 8
    assert "move_off_m" not in nav.result.recoveries[0]
    assert any(e["event"] == "nav.recovery_turn_unchecked" for e in logs)


# -- margin cells in a turn, the leading end of a step -------------------------------------------
def post(x_m: float, y_m: float) -> OccupancyMap:
    """A 5 x 5 m room (walls on the border) with one occupied cell at (x, y): a post."""
    occupancy = room()
    row, col = occupancy.world_to_cell(x_m, y_m)
    occupancy.grid[int(row), int(col)] = OCCUPIED
    return occupancy


def test_a_cell_beside_the_flank_may_stay_in_the_margin_but_not_come_under_the_body() -> None:
    # a post 0.365 m to the right of a robot heading east: in the margin (0.335-0.395 m), not
    # under the body. A small correction keeps it beside; a quarter turn brings it under the
    # body's rear half (the first version let that turn through: the post was in the margin)
    occupancy = post(2.525, 2.025)
    turns = TurnCheck(occupancy, length_m=LENGTH_M, width_m=WIDTH_M, margin_m=0.06)
    x_m, y_m = 2.525, 2.025 + 0.365
    assert turns.turn_free(x_m, y_m, 0.0, math.radians(1.0))
    assert not turns.turn_free(x_m, y_m, 0.0, math.radians(90.0))
    assert body_hits(occupancy, [(x_m, y_m, math.radians(90.0))]) == 1  # what it would have hit


def wall_ahead(face_y_m: float = 3.0) -> OccupancyMap:
    """The room with everything north of ``face_y_m`` occupied."""
    occupancy = room()
    rows, cols = np.indices(occupancy.grid.shape)
    _, ys = occupancy.cell_to_world(rows, cols)
    occupancy.grid[ys > face_y_m] = OCCUPIED
    return occupancy


def test_the_corridor_leaves_the_bumper_unchecked_and_the_rule_does_not() -> None:
    # heading north at a wall whose face is at y = 3.0: a step ending 0.45 m from it keeps the
    # corridor's clearance (0.37 m), but the bumper (0.495 m ahead) ends 4.5 cm into the wall
    occupancy = wall_ahead()
    turns = check(occupancy)
    start = (2.5, 1.5, math.pi / 2)
    assert StepCorridor(occupancy, CLEARANCE_M).segment_free(2.5, 1.5, 2.5, 2.55)
    assert body_hits(occupancy, [(2.5, 2.55, math.pi / 2)]) == 1
    assert not turns.move_free(*start, 1.05)
    assert turns.move_free(*start, 0.9)  # bumper and margin end 7 cm short of the wall
    # from a stop with the wall inside the margin ahead: back away, not on
    near = (2.5, 2.45, math.pi / 2)
    assert turns.move_free(*near, -0.3) and not turns.move_free(*near, 0.1)


def test_with_the_rule_the_navigator_never_steps_its_bumper_into_a_wall() -> None:
    occupancy = wall_ahead()
    goal = Waypoint(2.5, 2.62, "at the wall")  # the corridor alone lets the centre go there
    reached, base, _ = navigate(occupancy, (2.5, 1.5, math.pi / 2), goal, turns=None)
    assert reached and body_hits(occupancy, base.poses) > 0  # what the rule is for
    reached, base, logs = navigate(occupancy, (2.5, 1.5, math.pi / 2), goal, turns=check(occupancy))
    assert not reached
    assert body_hits(occupancy, base.poses) == 0
    assert any(e["event"] == "nav.step_refused" for e in logs)


def box(x0_m: float, y0_m: float, x1_m: float, y1_m: float, *, discs: tuple[tuple[float, float, float], ...] = ()
        ) -> OccupancyMap:
    """The room with the box [x0, x1] x [y0, y1] occupied (and round obstacles)."""
    occupancy = room(discs=discs)
    rows, cols = np.indices(occupancy.grid.shape)
    xs, ys = occupancy.cell_to_world(rows, cols)
    occupancy.grid[(xs >= x0_m) & (xs <= x1_m) & (ys >= y0_m) & (ys <= y1_m)] = OCCUPIED
    return occupancy


# the cabin's armchair case (fused, over the serial drivers): an armchair's corner 0.36 m off the
# rear-left flank, a plant ahead, the next vertex 50 deg to the right. Turning right swings the
# rear into the corner; no move back or ahead along the heading frees the turn (back closes on
# the armchair, ahead meets the plant) -- a part turn left and a move back do
CORNER_START = (2.3525, 1.868, 0.899)
ARMCHAIR = (1.0, 2.0, 2.0, 3.0)
PLANT_AHEAD = (3.1, 2.81, 0.3)


def boxed_in(escape: bool) -> tuple[bool, UnicycleBase, list[dict[str, object]], OccupancyMap]:
    # the default config's clearances: nav.step_clearance_m 0.4 (turn margin 0.065), planned
    # steps at 0.3675 m
    occupancy = box(*ARMCHAIR, discs=(PLANT_AHEAD,))
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, *CORNER_START)
    nav = Navigator(base, Truth(base, clock), clock, NavParams(distance_tolerance_m=0.1, settle_s=0.1),
                    step_checker=StepCorridor(occupancy, 0.3675),
                    turn_checker=TurnCheck(occupancy, length_m=LENGTH_M, width_m=WIDTH_M, margin_m=0.065))
    if not escape:
        nav._escape = lambda pose, heading_rad: None  # type: ignore[method-assign]
    with capture_logs() as logs:
        result = nav.run([Waypoint(3.8, 1.868, "east")])
    return result.waypoints[0].reached, base, logs, occupancy


def test_boxed_in_by_a_corner_and_a_plant_a_part_turn_and_a_move_make_room() -> None:
    reached, base, logs, occupancy = boxed_in(escape=False)
    assert not reached  # what the part turn is for: no straight move alone frees the turn
    reached, base, logs, occupancy = boxed_in(escape=True)
    assert reached, [e for e in logs if str(e["event"]).startswith("nav.")]
    assert body_hits(occupancy, base.poses) == 0
    [escape] = [e for e in logs if e["event"] == "nav.move_off" and "turn_first_deg" in e]
    assert float(str(escape["turn_first_deg"])) != 0.0
