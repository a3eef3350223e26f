"""Algorithm 1 on a scripted clock: angle wrap, step logic, tolerances and the safety paths.

The base here is a kinematic unicycle behind the real :class:`drivers.contracts.Base` (so the
command timeout and e-stop latch are the production ones); the pose source reads its true pose.
"""

from __future__ import annotations

import math
import os
import signal
import threading

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.geometry import Pose2D, angle_diff, heading_to, propagate, relative_motion, wrap_angle
from drivers.types import Odometry
from helpers import ScriptedClock
from helpers.bases import UnicycleBase
from huskyloc.errors import SafetyStopError
from huskyloc.nav.algorithm import Navigator, NavParams
from huskyloc.nav.types import NavListener, PoseEstimate, TickSample, Waypoint
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.safety import StepCorridor, StopSignals


class TruthSource:
    name = "truth"

    def __init__(self, base: UnicycleBase, clock: ScriptedClock):
        self.base, self.clock = base, clock
        self.calls = 0
        self.stale = False

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        self.calls += 1
        t = self.clock.now_s - (10.0 if self.stale else 0.0)
        return PoseEstimate(Pose2D(self.base.x_m, self.base.y_m, self.base.yaw_rad, t), self.name)


class Phases(NavListener):
    def __init__(self) -> None:
        self.ticks: list[TickSample] = []

    def on_tick(self, sample: TickSample) -> None:
        self.ticks.append(sample)

    def drive_lengths_m(self) -> list[float]:
        """Odometric length of each contiguous drive phase."""
        lengths, start = [], None
        last = None
        for t in [*self.ticks, None]:  # type: ignore[list-item]
            if t is not None and t.phase == "drive":
                start = start or t.odometry
                last = t.odometry
                continue
            if start is not None and last is not None:
                lengths.append(math.hypot(last.x_m - start.x_m, last.y_m - start.y_m))
            start = last = None
        return lengths


def _nav(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, **params: float):
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock, x, y, yaw)
    source = TruthSource(base, clock)
    phases = Phases()
    nav = Navigator(base, source, clock, NavParams(**params), listeners=[phases])  # type: ignore[arg-type]
    return clock, base, source, phases, nav


# -- geometry -----------------------------------------------------------------------------------
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    assert math.isclose(math.cos(wrapped), math.cos(angle), abs_tol=1e-9)
    assert math.isclose(math.sin(wrapped), math.sin(angle), abs_tol=1e-9)


def test_wrap_angle_boundaries() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert math.isclose(angle_diff(math.radians(-170), math.radians(170)), math.radians(20))
    assert math.isclose(angle_diff(math.radians(170), math.radians(-170)), math.radians(-20))
    assert heading_to(0, 0, -1, 0) == math.pi
    assert math.isclose(heading_to(1, 1, 1, 0), -math.pi / 2)


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-math.pi, math.pi),
       st.floats(-10, 10), st.floats(-10, 10), st.floats(-math.pi, math.pi))
def test_relative_motion_round_trip(x0: float, y0: float, a0: float, x1: float, y1: float, a1: float) -> None:
    start, end = Pose2D(x0, y0, a0), Pose2D(x1, y1, a1)
    moved = propagate(start, relative_motion(start, end), 0.0)
    assert math.isclose(moved.x_m, x1, abs_tol=1e-9) and math.isclose(moved.y_m, y1, abs_tol=1e-9)
    assert abs(angle_diff(moved.yaw_rad, a1)) < 1e-9


# -- Algorithm 1 --------------------------------------------------------------------------------
@pytest.mark.parametrize(("goal_x", "drives"), [(3.0, [1.0, 1.0, 1.0]), (2.3, [1.0, 1.0]), (1.2, [1.0])])
def test_steps_are_min_of_distance_and_step(goal_x: float, drives: list[float]) -> None:
    _, base, _, phases, nav = _nav()
    result = nav.run([Waypoint(goal_x, 0.0)])
    assert result.waypoints[0].reached
    assert phases.drive_lengths_m() == pytest.approx(drives, abs=0.03)
    assert math.hypot(base.x_m - goal_x, base.y_m) <= 0.5
    assert base.current_command().is_zero


def test_last_step_is_the_remaining_distance() -> None:
    _, base, _, phases, nav = _nav(step_m=1.0)
    nav.run([Waypoint(1.7, 0.0)])
    # D=1.7 -> drive 1.0 -> D=0.7 > T_d -> drive min(0.7, 1) -> D≈0
    assert phases.drive_lengths_m() == pytest.approx([1.0, 0.7], abs=0.03)
    assert abs(base.x_m - 1.7) < 0.05


def test_within_distance_tolerance_nothing_moves() -> None:
    _, base, source, phases, nav = _nav()
    result = nav.run([Waypoint(0.45, 0.1)])
    assert result.waypoints[0].reached and result.waypoints[0].iterations == 0
    assert not [t for t in phases.ticks if t.phase in ("rotate", "drive")]
    assert source.calls == 1 and (base.x_m, base.y_m) == (0.0, 0.0)


def test_heading_within_angle_tolerance_is_not_corrected() -> None:
    # 4 degrees off the heading to the goal: below T_a = 5 degrees, so it drives at once
    _, _base, _, phases, nav = _nav(yaw=math.radians(4.0))
    nav.run([Waypoint(3.0, 0.0)])
    first_motion = next(t.phase for t in phases.ticks if t.phase in ("rotate", "drive"))
    assert first_motion == "drive"


def test_rotation_takes_the_short_way_across_pi() -> None:
    # facing 170 deg, goal at -170 deg: turn +20 deg, never the -340 deg way round
    yaw0 = math.radians(170)
    goal = (3.0 * math.cos(math.radians(-170)), 3.0 * math.sin(math.radians(-170)))
    _, base, _, phases, nav = _nav(yaw=yaw0)
    nav.run([Waypoint(*goal)])
    rotations = [t.angular_radps for t in phases.ticks if t.phase == "rotate"]
    assert rotations and all(w > 0 for w in rotations)
    turned = sum(w for w in rotations) * nav.period_s
    assert math.degrees(turned) < 25
    assert math.hypot(base.x_m - goal[0], base.y_m - goal[1]) <= 0.5


def test_rotation_stops_within_angle_tolerance() -> None:
    _, base, _, phases, nav = _nav(yaw=0.0)
    nav.run([Waypoint(0.0, 3.0)])  # 90 degrees left
    first_drive = next(t for t in phases.ticks if t.phase == "drive")
    assert first_drive.odometry is not None
    assert abs(angle_diff(math.pi / 2, first_drive.odometry.yaw_rad)) <= math.radians(5.0)
    assert base.max_speed_seen <= 0.3 + 1e-9


def test_route_of_several_waypoints_including_behind() -> None:
    _, base, _, _, nav = _nav()
    route = [Waypoint(2, 0), Waypoint(2, 2), Waypoint(-1, 1), Waypoint(0, -1)]
    result = nav.run(route)
    assert all(w.reached for w in result.waypoints)
    assert math.hypot(base.x_m, base.y_m + 1) <= 0.5


# -- safety -------------------------------------------------------------------------------------
def test_stale_pose_stops_and_raises_after_pose_timeout() -> None:
    clock, base, source, _, nav = _nav(pose_timeout_s=1.0)
    source.stale = True
    t0 = clock.now_s
    with pytest.raises(SafetyStopError, match="no fresh pose"):
        nav.run([Waypoint(3.0, 0.0)])
    assert 1.0 <= clock.now_s - t0 <= 1.5
    assert base.current_command().is_zero and (base.x_m, base.y_m) == (0.0, 0.0)


class _StaleLater(NavListener):
    """Freezes odometry (encoder feed lost) once the robot is driving."""

    def __init__(self, base: UnicycleBase, clock: ScriptedClock):
        self.base, self.clock = base, clock
        self.frozen_at: float | None = None
        self.zero_at: float | None = None

    def on_tick(self, sample: TickSample) -> None:
        if sample.phase == "drive" and self.frozen_at is None and self.base.x_m > 0.5:
            self.base.odom_frozen = True
            self.frozen_at = self.clock.now_s
        if self.frozen_at is not None and self.zero_at is None and self.base.current_command().is_zero:
            self.zero_at = self.clock.now_s


def test_stale_odometry_stops_the_base_within_cmd_timeout() -> None:
    clock, base, _, _, nav = _nav(pose_timeout_s=1.0)
    watch = _StaleLater(base, clock)
    nav.listeners.append(watch)
    with pytest.raises(SafetyStopError, match="odometry stale"):
        nav.run([Waypoint(3.0, 0.0)])
    assert watch.frozen_at is not None and watch.zero_at is not None
    assert watch.zero_at - watch.frozen_at <= base.cmd_timeout_s
    assert base.current_command().is_zero


class _Trigger(NavListener):
    def __init__(self, after_ticks: int, action: object):
        self.after, self.action, self.count = after_ticks, action, 0

    def on_tick(self, sample: TickSample) -> None:
        self.count += 1
        if self.count == self.after:
            self.action()  # type: ignore[operator]


def test_estop_latches_and_motion_never_resumes() -> None:
    _, base, _, _phases, nav = _nav()
    nav.listeners.append(_Trigger(30, lambda: base.request_estop("operator")))
    with pytest.raises(SafetyStopError, match="estop"):
        nav.run([Waypoint(3.0, 0.0)])
    assert base.estop_latched and base.current_command().is_zero
    x_stop = base.x_m
    nav.clock.sleep(2.0)
    assert base.x_m == x_stop


def test_collision_latches_an_estop() -> None:
    _, base, _, _, nav = _nav()
    nav.listeners.append(_Trigger(30, lambda: setattr(base, "collision", True)))
    with pytest.raises(SafetyStopError):
        nav.run([Waypoint(3.0, 0.0)])
    assert base.estop_latched and base.estop_reason == "collision"


def test_stop_request_from_another_thread_zeroes_and_returns() -> None:
    _, base, _, _, nav = _nav()
    nav.listeners.append(_Trigger(40, lambda: threading.Thread(target=nav.request_stop).start()))
    result = nav.run([Waypoint(3.0, 0.0), Waypoint(0.0, 0.0)])
    assert result.stopped == "stop requested"
    assert base.current_command().is_zero and 0.0 < base.x_m < 3.0


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_stop_signals_while_driving_zero_the_base_and_stop(signum: signal.Signals) -> None:
    _, base, _, _, nav = _nav()
    nav.listeners.append(_Trigger(40, lambda: os.kill(os.getpid(), signum)))
    # wired as nav/daemon.py wires it once the route runs
    with StopSignals(lambda _name: nav.request_stop(), repeat_interrupts=False).installed() as signals:
        result = nav.run([Waypoint(3.0, 0.0), Waypoint(0.0, 0.0)])
    assert result.stopped == "stop requested"
    assert base.current_command().is_zero and 0.0 < base.x_m < 3.0
    assert signal.getsignal(signum) != signals.handler  # the daemon's handlers are gone again


def test_exception_in_the_loop_still_zeroes_the_base() -> None:
    _, base, _, _, nav = _nav()

    def boom() -> None:
        raise RuntimeError("listener bug")

    nav.listeners.append(_Trigger(30, boom))
    with pytest.raises(RuntimeError):
        nav.run([Waypoint(3.0, 0.0)])
    assert base.current_command().is_zero


def _wall_map() -> OccupancyMap:
    # 6 x 4 m, 5 cm cells, origin (-1, -2); a wall across x in [1.5, 1.7]
    grid = np.full((80, 120), FREE, dtype=np.int8)
    grid[:, 50:54] = OCCUPIED
    return OccupancyMap(grid=grid, resolution_m=0.05, origin=(-1.0, -2.0, 0.0))


def test_step_into_an_occupied_cell_is_refused() -> None:
    _, base, _, _phases, nav = _nav(max_blocked_steps=3)
    nav.step_checker = StepCorridor(_wall_map(), clearance_m=0.3)
    result = nav.run([Waypoint(3.0, 0.0)])
    assert not result.waypoints[0].reached and "blocked" in result.waypoints[0].reason
    assert base.x_m < 1.5 - 0.3 + 0.02  # stopped short of the wall's clearance
    assert base.current_command().is_zero


def test_waypoint_budget_gives_up_and_goes_on() -> None:
    _, _base, _, _, nav = _nav(max_iterations=1)
    result = nav.run([Waypoint(3.0, 0.0), Waypoint(1.0, 0.0)])
    assert [w.reached for w in result.waypoints] == [False, True]


# -- the same controller on the simulated Husky (accelerations, skid-steer odometry noise) ------
def test_on_the_sim_base_every_waypoint_is_reached_within_tolerance() -> None:
    from drivers.sim.devices import SimBase
    from drivers.sim.world import WorldOptions, open_world

    with open_world("config/worlds/apartment.yaml", WorldOptions(realtime_factor=0.0, seed=3)) as world:
        base = SimBase(world)

        class SimTruth:
            name = "sim-truth"

            def estimate(self, not_before_s: float) -> PoseEstimate | None:
                p = world.ground_truth()
                return PoseEstimate(p, self.name)

        phases = Phases()
        nav = Navigator(base, SimTruth(), world.clock, NavParams(), listeners=[phases])
        route = [Waypoint(6.2, 3.4), Waypoint(4.1, 4.4), Waypoint(4.0, 6.4)]
        finals = []

        class Final(NavListener):
            def on_waypoint(self, visit: int, waypoint: Waypoint, event: str, t_mono_s: float) -> None:
                if event == "reached":
                    p = world.ground_truth()
                    finals.append(math.hypot(p.x_m - waypoint.x_m, p.y_m - waypoint.y_m))

        nav.listeners.append(Final())
        result = nav.run(route)
        assert all(w.reached for w in result.waypoints)
        assert len(finals) == 3 and max(finals) <= 0.5
        assert world.robot.collisions == 0 and not base.estop_latched
        assert base.current_command().is_zero
        base.close()


class YawNoise:
    """A pose source whose yaw is off by +-20 degrees in turn: the inner loop cannot converge."""

    name = "noisy"

    def __init__(self, base: UnicycleBase, clock: ScriptedClock):
        self.base, self.clock, self.sign = base, clock, 1.0

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        self.sign = -self.sign
        return PoseEstimate(Pose2D(self.base.x_m, self.base.y_m, wrap_angle(self.base.yaw_rad + self.sign * 0.35),
                                   self.clock.now_s), self.name)


def test_rotations_that_never_converge_are_bounded() -> None:
    clock = ScriptedClock(1000.0)
    base = UnicycleBase(clock)
    nav = Navigator(base, YawNoise(base, clock), clock, NavParams(max_rotations=4))
    result = nav.run([Waypoint(3.0, 0.0)])
    assert not result.waypoints[0].reached and "rotations" in result.waypoints[0].reason
    assert base.current_command().is_zero


def test_a_safety_stop_is_never_reported_as_a_requested_stop() -> None:
    _, base, _, _, nav = _nav()

    def both() -> None:
        nav.request_stop()
        base.request_estop("operator")

    nav.listeners.append(_Trigger(30, both))
    with pytest.raises(SafetyStopError):
        nav.run([Waypoint(3.0, 0.0)])
    assert base.current_command().is_zero


def test_an_estop_latched_between_check_and_command_is_a_safety_stop() -> None:
    _, base, _, phases, nav = _nav()
    real_odometry = base.odometry

    def odometry_then_latch() -> Odometry:
        # another thread (the loop watchdog) latches after the loop's safety check, while it
        # reads the odometry it is about to steer by: set_velocity itself refuses
        if sum(t.phase == "drive" for t in phases.ticks) == 10 and not base.estop_latched:
            base.request_estop("navigation loop stalled")
        return real_odometry()

    base.odometry = odometry_then_latch  # type: ignore[method-assign]
    with pytest.raises(SafetyStopError, match="navigation loop stalled") as info:
        nav.run([Waypoint(3.0, 0.0)])
    assert type(info.value.__cause__).__name__ == "EStopLatchedError"
    assert base.current_command().is_zero
