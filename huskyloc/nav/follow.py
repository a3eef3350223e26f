"""Algorithm 1 along a planned path (``nav.planner: grid``; docs/navigation.md "Planner").

:class:`PlannedNavigator` is the paper's :class:`~huskyloc.nav.algorithm.Navigator` with one
change of *what* it drives to: for each waypoint it plans a path on the map
(:class:`~huskyloc.nav.planner.GridPlanner`) from a fresh estimate and runs Algorithm 1's
rotate/step/re-estimate loop, unchanged, to each vertex in turn — intermediate vertices with
``vertex_tolerance_m`` in place of T_d, the waypoint itself with T_d; T_a applies to every leg
(it is what keeps a step inside its corridor). It replans, from a new estimate, when:

- a step is refused by the map check (the estimate is off the planned corridor),
- the robot made a straight move to find room to turn (it left the planned path), or
- an estimate lands more than ``replan_jump_m`` from where the last one, moved on by odometry,
  put the robot (the pose source corrected itself, so the path was planned from a wrong start);

and gives the waypoint up after ``max_replans`` replans, or when no path reaches it from
where the robot is. A step is refused mostly in a narrow door, where a heading within T_a of
the vertex still puts the step's end outside the corridor; so after each refused step the rest
of that waypoint is driven with T_a halved, down to ``min_angle_tolerance_rad``. Before a step
counts as refused it is shortened to the longest part the map allows (down to ``min_step_m``):
driving that part and re-aiming gets past a corridor edge that a replan from the same pose
would meet again (the same plan). Which paths
were planned is told to ``plan_listeners`` (the route log).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import structlog

from drivers.clock import Clock
from drivers.contracts import Base
from drivers.geometry import Pose2D
from huskyloc.config import Config, NavConfig
from huskyloc.nav.algorithm import GiveUp, Navigator, NavParams, SourceHooks
from huskyloc.nav.planner import GridPlanner, NoPathError, Plan, PlannerParams, check_route_reachable
from huskyloc.nav.types import NavListener, PoseEstimate, PoseSource, StepChecker, TurnChecker, Waypoint
from huskyloc.nav.waypoints import Route
from huskyloc.occupancy import OccupancyMap
from huskyloc.safety import ContactDetector, PositionSample, StepCorridor

__all__ = ["FollowParams", "PlanListener", "PlannedNavigator", "route_planner"]

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class FollowParams:
    """``vertex_tolerance_m``: T_d at intermediate vertices; ``replan_jump_m``: an estimate this
    far from the odometric prediction replans; ``max_replans`` per waypoint;
    ``min_angle_tolerance_rad``: the floor T_a is halved towards after each refused step;
    a step the map refuses is shortened by ``shorten_by_m`` at a time down to ``min_step_m``
    before it counts as refused."""

    vertex_tolerance_m: float = 0.3
    replan_jump_m: float = 0.5
    max_replans: int = 10
    min_angle_tolerance_rad: float = math.radians(1.5)
    min_step_m: float = 0.1
    shorten_by_m: float = 0.05

    @classmethod
    def from_config(cls, nav: NavConfig) -> FollowParams:
        return cls(vertex_tolerance_m=nav.vertex_tolerance_m, replan_jump_m=nav.replan_jump_m,
                   max_replans=nav.max_replans)


def route_planner(config: Config, route: Route, occupancy: OccupancyMap) -> GridPlanner | None:
    """The planner for ``nav.planner: grid`` (None for ``none``), after planning every leg of
    ``route`` — from the simulated robot's start where the base is simulated — so that a
    waypoint no path reaches is refused (:class:`InputError`, exit 2) before anything moves."""
    if config.nav.planner == "none":
        return None
    corridor = StepCorridor(occupancy, config.nav.step_clearance_m)
    planner = GridPlanner(corridor, PlannerParams(config.nav.footprint_radius_m + config.map.inflation_margin_m))
    start: tuple[float, float] | None = None
    if config.base.backend == "sim":
        from huskyloc.simworld import load_world_spec

        pose = config.sim.start or load_world_spec(config).robot.start
        start = (float(pose[0]), float(pose[1]))
    plans = check_route_reachable(route.waypoints, planner, source=route.source, start=start,
                                  closed=route.mode == "loop" and route.loops != 1)
    log.info("nav.route_planned", legs=len(plans), length_m=round(sum(p.length_m for p in plans), 2))
    return planner


class PlanListener(Protocol):
    def on_plan(self, visit: int, plan: Plan, reason: str) -> None:
        """A plan for visit ``visit``: ``reason`` is ``start`` for the first, else why it replanned."""
        ...


class _Replan(Exception):  # noqa: N818 - internal control flow
    def __init__(self, reason: str, *, blocked: bool = False):
        super().__init__(reason)
        self.reason = reason
        self.blocked = blocked


class PlannedNavigator(Navigator):
    """:class:`Navigator` that follows planned vertices; see the module docstring."""

    def __init__(self, base: Base, pose_source: PoseSource, clock: Clock, params: NavParams, *,
                 planner: GridPlanner, follow: FollowParams, step_checker: StepChecker | None = None,
                 turn_checker: TurnChecker | None = None, listeners: Sequence[NavListener] = (),
                 plan_listeners: Sequence[PlanListener] = (), contact: ContactDetector | None = None,
                 position: Callable[[], PositionSample | None] | None = None,
                 on_link_lost: Callable[[], None] | None = None, hooks: SourceHooks | None = None):
        super().__init__(base, pose_source, clock, params, step_checker=step_checker, turn_checker=turn_checker,
                         listeners=listeners,
                         contact=contact, position=position, on_link_lost=on_link_lost, hooks=hooks)
        self.planner = planner
        self.follow = follow
        self.plan_listeners = list(plan_listeners)
        self._waypoint_params = params
        self._following = False

    def reach(self, waypoint: Waypoint, t_start_s: float) -> None:
        """Plan, then Algorithm 1 to each vertex; replan on a refused step or a jump."""
        replans, reason = 0, "start"
        angle_tolerance_rad = self._waypoint_params.angle_tolerance_rad
        try:
            while True:
                self._following = False
                if self.clock.monotonic() - t_start_s > self._waypoint_params.waypoint_timeout_s:
                    raise GiveUp(f"waypoint timeout ({self._waypoint_params.waypoint_timeout_s:.0f} s)")
                pose = self.estimate_pose(waypoint)
                try:
                    plan = self.planner.plan(pose.x_m, pose.y_m, waypoint.x_m, waypoint.y_m)
                except NoPathError as exc:
                    raise GiveUp(f"no path on the map: {exc}") from exc
                for listener in self.plan_listeners:
                    listener.on_plan(self._visit, plan, reason)
                log.info("nav.plan", visit=self._visit, reason=reason, vertices=len(plan.vertices),
                         length_m=round(plan.length_m, 3))
                try:
                    self._follow_plan(plan, waypoint, t_start_s, angle_tolerance_rad)
                    return
                except _Replan as exc:
                    replans += 1
                    reason = exc.reason
                    if exc.blocked:
                        angle_tolerance_rad = max(self.follow.min_angle_tolerance_rad, angle_tolerance_rad / 2)
                    log.info("nav.replan", visit=self._visit, replans=replans, reason=reason)
                    if replans > self.follow.max_replans:
                        raise GiveUp(f"replanned {self.follow.max_replans} times (last: {reason})") from exc
        finally:
            self._following = False
            self.params = self._waypoint_params

    def _follow_plan(self, plan: Plan, waypoint: Waypoint, t_start_s: float, angle_tolerance_rad: float) -> None:
        self._following = True
        final_params = replace(self._waypoint_params, angle_tolerance_rad=angle_tolerance_rad)
        vertex_params = replace(final_params, distance_tolerance_m=self.follow.vertex_tolerance_m)
        for x_m, y_m in plan.intermediate:
            self.params = vertex_params
            self.drive_to(Waypoint(x_m, y_m, f"{waypoint.name}:vertex"), t_start_s)
        self.params = final_params
        self.drive_to(waypoint, t_start_s)

    def step_length_m(self, pose: PoseEstimate, step_m: float) -> float:
        """The whole step if the map allows it, else the longest shorter one down to
        ``min_step_m``: a step along a segment that grazes the corridor's edge (past a door
        frame, or when the heading is a degree off the vertex) is refused whole while its first
        part is free, and driving that part, then re-aiming, reaches the vertex where a replan
        from the same pose would only plan the same segment again."""
        if not self._following or self.step_checker is None:
            return super().step_length_m(pose, step_m)
        if self.step_free(pose, step_m):
            return step_m
        shorter_m = step_m - self.follow.shorten_by_m
        while shorter_m >= self.follow.min_step_m:
            if self.step_free(pose, shorter_m):
                log.info("nav.step_shortened", x_m=round(pose.x_m, 3), y_m=round(pose.y_m, 3),
                         step_m=round(step_m, 3), shortened_m=round(shorter_m, 3))
                return shorter_m
            shorter_m -= self.follow.shorten_by_m
        return super().step_length_m(pose, step_m)  # refused: the base logs it (and checks once more)

    def turn_refused(self, pose: PoseEstimate, turn_rad: float) -> None:
        if self._following:
            raise _Replan(f"no room to turn {math.degrees(turn_rad):.0f} deg", blocked=True)
        super().turn_refused(pose, turn_rad)

    def moved_off(self, estimate: PoseEstimate) -> None:
        if self._following:  # off the planned path: the leg from here to the vertex was never planned
            raise _Replan("moved off the path to make room to turn")

    def step_refused(self) -> None:
        if self._following:
            raise _Replan("step blocked on the map", blocked=True)

    def estimate_taken(self, estimate: PoseEstimate, predicted: Pose2D | None) -> None:
        if self._following and predicted is not None:
            jump_m = math.hypot(estimate.x_m - predicted.x_m, estimate.y_m - predicted.y_m)
            if jump_m > self.follow.replan_jump_m:
                raise _Replan(f"estimate jumped {jump_m:.2f} m")
