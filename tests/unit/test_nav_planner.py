"""The grid planner (huskyloc/nav/planner.py) and Algorithm 1 along its plans (nav/follow.py).

Maps are built cell by cell (a two-room map with two doors) or rasterised from the cabin world
file (no MuJoCo needed); the navigator runs a kinematic unicycle on the scripted clock.
Geometric assertions use whole cells or tolerances of a cell or more: nothing depends on the
last bit of a float.
"""

from __future__ import annotations

import itertools
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs

from drivers.geometry import Pose2D
from drivers.sim.geometry import build_solids
from drivers.sim.mapgen import rasterise
from drivers.sim.spec import load_world
from helpers import ScriptedClock
from helpers.bases import UnicycleBase
from huskyloc.cli import main
from huskyloc.config import load_config
from huskyloc.errors import InputError
from huskyloc.nav.algorithm import NavParams
from huskyloc.nav.daemon import step_floor_m
from huskyloc.nav.follow import FollowParams, PlannedNavigator
from huskyloc.nav.planner import GridPlanner, NoPathError, Plan, PlannerParams, check_route_reachable
from huskyloc.nav.route import RouteRecorder, build_report
from huskyloc.nav.types import PoseEstimate, Waypoint
from huskyloc.nav.waypoints import load_route, validate_route
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.safety import StepCorridor, load_map

RES_M = 0.05
INFLATION_M = 0.4  # nav.step_clearance_m
TURN_M = 0.7  # nav.footprint_radius_m + map.inflation_margin_m
DOOR_A = (0.8, 2.0)  # x range of the doors in the wall at y = 3 m
DOOR_B = (3.4, 4.6)


def two_rooms(*, doors: tuple[tuple[float, float], ...] = (DOOR_A, DOOR_B)) -> OccupancyMap:
    """5 x 6 m, walls on the border and along y = 3 m (two cells thick) with ``doors``."""
    width, height = round(5.0 / RES_M), round(6.0 / RES_M)
    grid = np.full((height, width), FREE, dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    wall_rows = [height - 1 - round(3.0 / RES_M) + k for k in (0, 1)]  # cells spanning y 2.95..3.05
    grid[wall_rows, :] = OCCUPIED
    for x0, x1 in doors:
        grid[np.ix_(wall_rows, list(range(round(x0 / RES_M), round(x1 / RES_M))))] = FREE
    return OccupancyMap(grid=grid, resolution_m=RES_M, source="two rooms")


@cache
def cabin() -> OccupancyMap:
    spec = load_world("config/worlds/cabin.yaml")
    g = rasterise(spec, build_solids(spec))
    return OccupancyMap.from_pixels(g.pixels, g.resolution_m, (*g.origin_xy, 0.0), source="cabin")


def planner_for(occupancy: OccupancyMap) -> GridPlanner:
    return GridPlanner(StepCorridor(occupancy, INFLATION_M), PlannerParams(TURN_M))


@cache
def cabin_planner() -> GridPlanner:
    return planner_for(cabin())


def crossing_x(plan: Plan, y_m: float) -> list[float]:
    """Where the plan's segments cross the line y = ``y_m``."""
    xs = []
    for (x0, y0), (x1, y1) in zip(plan.vertices, plan.vertices[1:], strict=False):
        if (y0 - y_m) * (y1 - y_m) < 0:
            xs.append(x0 + (x1 - x0) * (y_m - y0) / (y1 - y0))
    return xs


def sampled(plan: Plan, spacing_m: float = RES_M / 4) -> np.ndarray:
    points = []
    for (x0, y0), (x1, y1) in zip(plan.vertices, plan.vertices[1:], strict=False):
        n = max(2, math.ceil(math.hypot(x1 - x0, y1 - y0) / spacing_m) + 1)
        t = np.linspace(0.0, 1.0, n)
        points.append(np.stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)], axis=1))
    return np.concatenate(points)


#: the corridor check samples every half cell, so a segment may clip the corner of a band cell
#: between two samples: half a cell is what "clears the walls by the inflation" can mean
CORNER_M = RES_M / 2


def min_clearance_m(occupancy: OccupancyMap, points: np.ndarray) -> float:
    rows, cols = occupancy.world_to_cell(points[:, 0], points[:, 1])
    return float(occupancy.clearance_grid()[rows, cols].min())


# -- the planner ----------------------------------------------------------------------------
def test_path_goes_through_the_middle_of_the_door() -> None:
    occupancy = two_rooms()
    # the straight line crosses the wall at x 1.75, inside door A's inflated band (> 1.6)
    plan = planner_for(occupancy).plan(1.0, 1.2, 2.5, 4.8)
    assert plan.vertices[0] == (1.0, 1.2) and plan.vertices[-1] == (2.5, 4.8)
    crossings = crossing_x(plan, 3.0)
    assert len(crossings) == 1
    assert abs(crossings[0] - sum(DOOR_A) / 2) <= 2 * RES_M, plan.vertices
    assert len(plan.vertices) >= 3  # it had to bend


def test_path_clears_walls_by_the_inflation_and_its_segments_are_corridor_free() -> None:
    occupancy = two_rooms()
    checker = StepCorridor(occupancy, INFLATION_M)
    for start, goal in (((1.0, 1.2), (2.5, 4.8)), ((4.2, 0.8), (0.9, 5.1)), ((2.5, 1.5), (2.6, 4.5))):
        plan = planner_for(occupancy).plan(*start, *goal)
        assert min_clearance_m(occupancy, sampled(plan)) >= INFLATION_M - CORNER_M
        assert min_clearance_m(occupancy, np.array(plan.path_xy)) >= INFLATION_M
        for (x0, y0), (x1, y1) in zip(plan.vertices, plan.vertices[1:], strict=False):
            assert checker.segment_free(x0, y0, x1, y1), ((x0, y0), (x1, y1))
        assert plan.length_m >= math.dist(start, goal)


@pytest.mark.parametrize("slack_m", [0.0, 0.05])
def test_a_step_along_a_planned_segment_a_few_degrees_off_is_free_where_the_map_leaves_room(slack_m: float) -> None:
    # Algorithm 1 steps along its estimated heading, up to T_a off the segment: a segment that
    # grazes the band's edge refuses those steps (in the cabin a fused run gave the bedroom door
    # up so). With the sight slack (the default) a segment keeps a cell off the edge wherever
    # the grid path leaves room: every refused step is on a segment that had no such room, or
    # starts (an estimate) within a cell of the band.
    occupancy = cabin()
    corridor = StepCorridor(occupancy, 0.37)  # config/sim-cabin.yaml
    sight = StepCorridor(occupancy, 0.37 + 0.05)
    planner = GridPlanner(corridor, PlannerParams(TURN_M, sight_slack_m=slack_m))
    starts = [(4.92, 9.77), (4.45, 9.93), (5.3, 9.7), (3.5, 5.6), (2.0, 12.0), (5.5, 12.5), (1.8, 9.9)]
    goals = [(1.2, 1.8), (5.2, 6.0), (5.6, 9.8), (5.5, 12.5), (3.3, 10.2), (2.0, 12.0), (2.2, 7.2), (3.0, 4.5)]
    # what nav checks a planned leg's steps with (nav/daemon.py): half the side margin nearer
    floor = StepCorridor(occupancy, step_floor_m(load_config(None, ["nav.step_clearance_m=0.37"])))
    refused = refused_with_room = refused_by_floor = 0
    for a in starts:
        for b in goals:
            vertices = planner.plan(*a, *b).vertices
            for (x0, y0), (x1, y1) in itertools.pairwise(vertices):
                heading, step_m = math.atan2(y1 - y0, x1 - x0), min(1.0, math.hypot(x1 - x0, y1 - y0))
                for off_deg in (-2.0, 2.0):
                    h = heading + math.radians(off_deg)
                    free = corridor.segment_free(x0, y0, x0 + step_m * math.cos(h), y0 + step_m * math.sin(h))
                    refused += not free
                    # with room: the segment keeps the slack, from a start that has it
                    room = sight.is_free(x0, y0) and sight.segment_free(x0, y0, x1, y1)
                    refused_with_room += not free and room
                    refused_by_floor += not floor.segment_free(x0, y0, x0 + step_m * math.cos(h),
                                                               y0 + step_m * math.sin(h))
    if slack_m == 0.0:
        assert refused > 5  # what the slack is for
    else:
        assert refused_with_room == 0
        assert refused <= 2
        assert refused_by_floor == 0


def test_intermediate_vertices_leave_room_to_turn_where_there_is_room() -> None:
    plan = planner_for(two_rooms()).plan(1.0, 1.2, 2.5, 4.8)
    for x, y in plan.intermediate:
        assert two_rooms().clearance_m(x, y) >= TURN_M - RES_M


def test_a_new_blocked_cell_moves_the_plan_to_the_other_door() -> None:
    planner = planner_for(two_rooms())
    before = planner.plan(1.0, 1.2, 2.5, 4.8)
    assert abs(crossing_x(before, 3.0)[0] - sum(DOOR_A) / 2) <= 2 * RES_M
    assert planner.mark_occupied(sum(DOOR_A) / 2, 3.0, radius_m=0.3) > 0
    after = planner.plan(1.0, 1.2, 2.5, 4.8)
    assert abs(crossing_x(after, 3.0)[0] - sum(DOOR_B) / 2) <= 2 * RES_M, after.vertices
    assert after.length_m > before.length_m


def test_no_path_through_a_door_narrower_than_the_corridor() -> None:
    occupancy = two_rooms(doors=((1.0, 1.6),))  # 0.6 m < 2 x 0.4 m
    with pytest.raises(NoPathError, match="no path"):
        planner_for(occupancy).plan(1.0, 1.2, 2.5, 4.8)


def test_unreachable_waypoint_is_named_before_anything_moves() -> None:
    planner = planner_for(two_rooms(doors=((1.0, 1.6),)))
    waypoints = [Waypoint(1.0, 1.2), Waypoint(3.5, 1.5), Waypoint(2.5, 4.8, "north")]
    with pytest.raises(InputError, match=r"route.yaml: waypoints\[2\] \(2.5, 4.8\): no path reaches it "
                                         r"from waypoints\[1\] \(3.5, 1.5\)"):
        check_route_reachable(waypoints, planner, source="route.yaml")
    with pytest.raises(InputError, match=r"waypoints\[0\] \(1, 1.2\): no path reaches it from the start"):
        check_route_reachable(waypoints[:2], planner, source="route.yaml", start=(2.5, 4.8))


def test_a_start_inside_the_inflated_band_leaves_it_first() -> None:
    occupancy = two_rooms()
    plan = planner_for(occupancy).plan(2.5, 0.3, 2.5, 4.8)  # 0.25 m from the south wall
    checker = StepCorridor(occupancy, INFLATION_M)
    (x0, y0), (x1, y1) = plan.vertices[:2]
    assert checker.segment_free(x0, y0, x1, y1)
    assert occupancy.clearance_m(x1, y1) > occupancy.clearance_m(x0, y0)


# -- the cabin and its tour ----------------------------------------------------------------
def test_cabin_bedroom_is_reached_through_its_nearer_door() -> None:
    # from the living room the bedroom's own door (x 1.6-2.8 at y 8.5) is shorter than the way
    # round through the corridor (x 5.0-6.3, then the corridor door at x 4.2)
    plan = cabin_planner().plan(3.5, 5.6, 1.5, 11.5)
    assert min_clearance_m(cabin(), sampled(plan)) >= INFLATION_M - CORNER_M
    assert any(1.6 < x < 2.8 for x in crossing_x(plan, 8.5))
    assert not any(5.0 < x < 6.3 for x in crossing_x(plan, 8.5))


def test_every_leg_of_the_shipped_cabin_tour_is_planned() -> None:
    config = load_config("config/sim-cabin.yaml")
    place = load_map(config)
    assert place is not None and place.name == "cabin"
    route = load_route(config.nav.waypoints or "")
    assert route.source.endswith("config/waypoints/cabin-tour.yaml")
    validate_route(route, place.occupancy, margin_m=config.nav.footprint_radius_m + config.map.inflation_margin_m)
    assert len(route.waypoints) >= 10
    start = tuple(load_world("config/worlds/cabin.yaml").robot.start[:2])
    planner = GridPlanner(StepCorridor(place.occupancy, config.nav.step_clearance_m), PlannerParams(TURN_M))
    plans = check_route_reachable(route.waypoints, planner, source=route.source, start=start)
    assert len(plans) == len(route.waypoints)
    # every passable door, both ways: (wall line, axis, door span)
    doors = {"living-corridor": ("y", 8.5, (5.0, 6.3)), "corridor-bedroom": ("x", 4.2, (9.6, 10.7)),
             "corridor-bathroom": ("y", 11.0, (5.1, 6.2)), "living-bedroom": ("y", 8.5, (1.6, 2.8))}
    for name, (axis, line, (lo, hi)) in doors.items():
        directions = set()
        for plan in plans:
            for (x0, y0), (x1, y1) in zip(plan.vertices, plan.vertices[1:], strict=False):
                a0, a1, b0, b1 = (y0, y1, x0, x1) if axis == "y" else (x0, x1, y0, y1)
                if (a0 - line) * (a1 - line) < 0:
                    at = b0 + (b1 - b0) * (line - a0) / (a1 - a0)
                    if lo < at < hi:
                        directions.add(a1 > a0)
        assert directions == {True, False}, name


# -- Algorithm 1 along the plan ------------------------------------------------------------
class BiasedTruth:
    """A pose sensor that reads ``offset`` off on the estimates numbered in ``biased`` (from 1)."""

    name = "truth"

    def __init__(self, base: UnicycleBase, clock: ScriptedClock, *, offset: tuple[float, float] = (0.0, 0.0),
                 biased: range = range(0)):
        self.base, self.clock, self.offset, self.biased = base, clock, offset, biased
        self.calls = 0

    def estimate(self, not_before_s: float) -> PoseEstimate:
        self.calls += 1
        dx, dy = self.offset if self.calls in self.biased else (0.0, 0.0)
        return PoseEstimate(Pose2D(self.base.x_m + dx, self.base.y_m + dy, self.base.yaw_rad, self.clock.monotonic()),
                            "truth")


class Plans:
    def __init__(self) -> None:
        self.reasons: list[str] = []

    def on_plan(self, visit: int, plan: Plan, reason: str) -> None:
        self.reasons.append(reason)


def drive(start: tuple[float, float, float], waypoints: list[Waypoint], **source_args: object):
    occupancy = two_rooms()
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, *start)
    source = BiasedTruth(base, clock, **source_args)  # type: ignore[arg-type]
    plans = Plans()
    nav = PlannedNavigator(base, source, clock, NavParams(distance_tolerance_m=0.1, settle_s=0.1),
                           planner=planner_for(occupancy), follow=FollowParams(vertex_tolerance_m=0.25),
                           step_checker=StepCorridor(occupancy, INFLATION_M), plan_listeners=[plans])
    return nav.run(waypoints), base, plans, occupancy


def test_algorithm_1_follows_the_plan_through_the_door_to_t_d() -> None:
    result, base, plans, occupancy = drive((1.0, 1.2, 0.0), [Waypoint(2.5, 4.8), Waypoint(4.0, 1.0)])
    assert [w.reached for w in result.waypoints] == [True, True], result
    assert math.hypot(base.x_m - 4.0, base.y_m - 1.0) <= 0.1
    assert plans.reasons == ["start", "start"]
    # the true track never left the corridor the steps were checked for
    assert min_clearance_m(occupancy, np.array(base.track)) >= INFLATION_M - 0.1


def test_a_refused_step_replans_from_a_new_estimate() -> None:
    # planned from the true pose straight through door A's middle, 0.35 m short of the wall;
    # then two estimates read 0.45 m east (less than a jump): 0.38 m from the door's east jamb,
    # inside the 0.4 m band, where every step towards the goal nears the jamb and is refused,
    # however short; the plan is made again from the next (true) estimate
    result, _, plans, _ = drive((1.4, 2.6, math.pi / 2), [Waypoint(1.4, 4.5)], offset=(0.45, 0.0),
                                biased=range(2, 4))
    assert result.waypoints[0].reached, result
    assert "step blocked on the map" in plans.reasons[1:], plans.reasons


def test_a_step_grazing_the_corridor_is_shortened_not_replanned() -> None:
    # T_a 15 deg, the robot 13.6 deg off a goal 0.8 m east, 0.55 m north of the south wall's
    # inner edge: the whole step, aimed 10 deg south, would end 0.36 m from the wall (inside the
    # 0.4 m band) and is refused; its first half is free. A replan from the same pose would plan
    # the same segment: the navigator drives the free part, then turns and steps to the goal.
    occupancy = two_rooms()
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, 1.0, 0.55, math.radians(-10.0))
    plans = Plans()
    nav = PlannedNavigator(base, BiasedTruth(base, clock), clock,
                           NavParams(distance_tolerance_m=0.1, angle_tolerance_rad=math.radians(15.0), settle_s=0.1),
                           planner=planner_for(occupancy), follow=FollowParams(vertex_tolerance_m=0.25),
                           step_checker=StepCorridor(occupancy, INFLATION_M), plan_listeners=[plans])
    with capture_logs() as logs:
        result = nav.run([Waypoint(1.8, 0.6)])
    assert result.waypoints[0].reached, result
    assert plans.reasons == ["start"]
    shortened = [e for e in logs if e["event"] == "nav.step_shortened"]
    assert shortened and shortened[0]["step_m"] == pytest.approx(0.8, abs=0.01), logs
    assert 0.1 <= shortened[0]["shortened_m"] < 0.8
    assert not [e for e in logs if e["event"] == "nav.step_refused"]
    assert min_clearance_m(occupancy, np.array(base.track)) >= INFLATION_M - RES_M


def test_an_estimate_jump_replans() -> None:
    result, _, plans, _ = drive((1.0, 1.2, 0.0), [Waypoint(2.5, 4.8)], offset=(0.0, -0.6), biased=range(1, 2))
    assert result.waypoints[0].reached, result
    assert any(r.startswith("estimate jumped") for r in plans.reasons), plans.reasons


def test_the_route_report_gives_planned_and_driven_length_and_replans(tmp_path: Path) -> None:
    occupancy = two_rooms()
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, 1.0, 1.2, 0.0)
    recorder = RouteRecorder(tmp_path, None)
    source = BiasedTruth(base, clock, offset=(0.0, -0.6), biased=range(1, 2))  # one jump: one replan
    nav = PlannedNavigator(base, source, clock, NavParams(distance_tolerance_m=0.1, settle_s=0.1),
                           planner=planner_for(occupancy), follow=FollowParams(vertex_tolerance_m=0.25),
                           step_checker=StepCorridor(occupancy, INFLATION_M), listeners=[recorder],
                           plan_listeners=[recorder])
    result = nav.run([Waypoint(2.5, 4.8), Waypoint(4.0, 1.0)])
    report = build_report(recorder, result)
    recorder.close()
    first, second = report["waypoints"]
    assert [first["replans"], second["replans"]] == [1, 0]
    assert first["reached"] and second["reached"]
    # the first plan started 0.6 m off; the second from where the first visit ended
    straight_m = math.dist((2.5, 4.8), (4.0, 1.0))
    assert second["planned_m"] > straight_m + 0.2  # the straight line hits door B's west jamb
    assert second["planned_m"] - 0.3 <= second["driven_m"] <= second["planned_m"] + 0.5
    assert [reason for _, _, reason in recorder.plans][:2] == ["start", "estimate jumped 0.60 m"]


def test_nav_refuses_a_waypoint_no_path_reaches_before_any_device_opens(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    # beside the bedroom's east wall, between the bed and the desk: roomy, but walled in
    route = tmp_path / "pocket.yaml"
    route.write_text("waypoints:\n  - {x_m: 3.0, y_m: 4.5}\n  - {x_m: 3.3, y_m: 13.7}\n")
    code = main(["nav", "--config", "config/sim-cabin.yaml", "--waypoints", str(route), "--report",
                 str(tmp_path / "r"), "--set", "nav.pose_source=beacon", "--log-level", "warning"])
    assert code == 2
    err = capsys.readouterr().err
    assert f"{route}: waypoints[1] (3.3, 13.7): no path reaches it from waypoints[0] (3, 4.5)" in err
    assert not (tmp_path / "r").exists()  # nothing opened, nothing moved
