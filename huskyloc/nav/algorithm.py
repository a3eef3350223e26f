"""Algorithm 1 of Holder & Shafique as a clock-injected controller over a :class:`Base`.

For each waypoint (x, y)::

    P ← estimate pose
    while D(P, waypoint) > T_d:
        H ← heading from P to the waypoint
        while |P_θ − H| > T_a:
            rotate by odometry until within T_a of the commanded relative angle H − P_θ
            P ← estimate pose
        drive min(D, step) straight ahead by odometry
        P ← estimate pose

Motion is measured by wheel odometry only; the pose source (localiser, beacon or fused) is
consulted only at the estimate steps, with the base stopped and settled. Around the paper's
loop this controller adds only safety (DESIGN.md §8): every tick checks the stop request, the
e-stop/collision flags, a contact (:class:`~huskyloc.safety.ContactDetector`: the wheels against
the command, the beacon's net displacement against the odometry where a beacon is given; a
contact latches the e-stop ``collision`` and ends the run as a safety stop, exit 3) and the
odometry's age; a stale pose stops the base and is waited for
up to ``pose_timeout_s``; a step whose corridor is not free on the map is refused; a turn whose
sweep of the base's rectangle is not free (``turn_checker``, :mod:`huskyloc.safety.turning`) is
not made: the robot first backs or moves straight to where it is free (:meth:`Navigator._move_off`),
else the target is given up; and the base is zeroed on every way out of :meth:`Navigator.run`.

Two additions, off unless the pose source offers them (``nav.pose_source: fused``):

- **estimates while driving** (``tracker``): every tick of a step asks the source for an
  estimate aligned with the odometry; once one is accepted the step steers towards the leg's
  end from the belief (``steer_gain`` rad/s per rad) instead of holding its odometric heading,
  and a step whose rest, seen from the new belief, leaves the map's corridor ends early (the
  loop re-estimates at rest and decides again);
- **recovery when lost** (``recoverer`` + ``recovery``): when the source says it is lost at an
  estimate, the base turns in place in ``views`` stops, one raw measurement at each, and the
  source restarts from their consensus (:mod:`huskyloc.nav.recovery`); after
  ``max_attempts`` turns without one it is a safety stop (exit 3) saying why.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import structlog

from drivers.clock import Clock
from drivers.contracts import Base
from drivers.errors import EStopLatchedError
from drivers.geometry import Pose2D, angle_diff, distance_m, heading_to, propagate, relative_motion
from drivers.types import Odometry
from huskyloc.config import NavConfig
from huskyloc.errors import SafetyStopError
from huskyloc.nav.recovery import RecoveryParams, consensus
from huskyloc.nav.types import (
    NavListener,
    Phase,
    PoseEstimate,
    PoseSource,
    RecoveringPoseSource,
    StepChecker,
    TickSample,
    TrackingPoseSource,
    TurnChecker,
    Waypoint,
)
from huskyloc.reconnect import BaseLinkLostError
from huskyloc.safety import ContactDetector, PositionSample

__all__ = ["GiveUp", "NavParams", "NavResult", "Navigator", "SourceHooks", "StopRequested", "WaypointResult"]

log = structlog.get_logger(__name__)

#: the increment of a straight move made when there is no room to turn (:meth:`Navigator._move_off`)
MOVE_OFF_STEP_M = 0.1


class StopRequested(Exception):  # noqa: N818 - a control-flow signal, not an error
    """An orderly stop was requested (SIGTERM/SIGINT); the base has been zeroed."""


@dataclass(frozen=True)
class NavParams:
    """Algorithm 1's parameters and the controller's rates (from :class:`NavConfig`)."""

    distance_tolerance_m: float = 0.5
    angle_tolerance_rad: float = math.radians(5.0)
    step_m: float = 1.0
    linear_mps: float = 0.3
    angular_radps: float = 0.5
    control_hz: float = 20.0
    settle_s: float = 0.3
    max_pose_age_s: float = 0.5
    max_odometry_age_s: float = 0.2
    pose_timeout_s: float = 3.0
    waypoint_timeout_s: float = 300.0
    max_iterations: int = 50
    max_rotations: int = 10
    max_blocked_steps: int = 3
    heading_hold_gain: float = 0.0

    @classmethod
    def from_config(cls, nav: NavConfig, *, cmd_timeout_s: float) -> NavParams:
        return cls(
            distance_tolerance_m=nav.distance_tolerance_m,
            angle_tolerance_rad=math.radians(nav.angle_tolerance_deg),
            step_m=nav.step_m, linear_mps=nav.linear_mps, angular_radps=nav.angular_radps,
            control_hz=nav.control_hz, settle_s=nav.settle_s, max_pose_age_s=nav.max_pose_age_s,
            # stale odometry must be noticed, and the base zeroed, within the command timeout
            max_odometry_age_s=min(nav.max_odometry_age_s, cmd_timeout_s - 1.0 / nav.control_hz),
            pose_timeout_s=nav.pose_timeout_s, waypoint_timeout_s=nav.waypoint_timeout_s,
            max_iterations=nav.max_iterations, max_rotations=nav.max_rotations,
            max_blocked_steps=nav.max_blocked_steps,
            heading_hold_gain=nav.heading_hold_gain)


@dataclass
class WaypointResult:
    visit: int
    waypoint: Waypoint
    reached: bool
    iterations: int
    t_start_s: float
    t_end_s: float
    reason: str = ""


@dataclass
class NavResult:
    waypoints: list[WaypointResult] = field(default_factory=list)
    t_start_s: float = 0.0
    t_end_s: float = 0.0
    #: "" when the route completed; else why it ended early
    stopped: str = ""
    #: each recovery when lost: visit, reason, attempts, votes, views, recovered
    recoveries: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class SourceHooks:
    """What a pose source offers the navigator beyond estimates at rest (module doc):
    ``tracker`` estimates while driving, steered by ``steer_gain`` rad/s per rad; ``recoverer``
    re-initialises from a consensus after a turn of ``recovery``; ``is_free`` is where on the
    map the robot's centre may stand (for the consensus)."""

    tracker: TrackingPoseSource | None = None
    steer_gain: float = 0.0
    recoverer: RecoveringPoseSource | None = None
    recovery: RecoveryParams | None = None
    is_free: Callable[[float, float], bool] | None = None


class _OdometryLost(Exception):  # noqa: N818 - internal control flow
    """Odometry went stale during a motion; the motion is abandoned and the pose re-estimated."""


class _StepCutShort(Exception):  # noqa: N818 - internal control flow
    """A tracked estimate showed the rest of a step leaving its corridor; the step ends here."""


class GiveUp(Exception):  # noqa: N818 - control flow, not an error
    """Raised by a waypoint's strategy (:meth:`Navigator.reach`) to give the waypoint up; the
    base is stopped and the route goes on with the next one."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Navigator:
    """Drives ``base`` through waypoints with Algorithm 1.

    ``run`` is blocking and single-threaded; :meth:`request_stop` may be called from any thread
    (a signal handler) and takes effect within one tick.
    """

    def __init__(self, base: Base, pose_source: PoseSource, clock: Clock, params: NavParams, *,
                 step_checker: StepChecker | None = None, turn_checker: TurnChecker | None = None,
                 listeners: Sequence[NavListener] = (), contact: ContactDetector | None = None,
                 position: Callable[[], PositionSample | None] | None = None,
                 on_link_lost: Callable[[], None] | None = None, hooks: SourceHooks | None = None):
        """``contact``: the contact detector fed every tick (None: none; the daemon always
        passes one); ``position``: the beacon's latest position for its position evidence;
        ``on_link_lost``: called, base stopped, when the base's link is lost mid-route; it
        returns once the link is back (the current waypoint then resumes from a new estimate)
        or raises (None: a lost link is a safety stop at once). ``hooks``: what the pose source
        offers beyond estimates at rest (module doc; None: the paper's navigator)."""
        self.base = base
        hooks = hooks or SourceHooks()
        self.tracker = hooks.tracker
        self.steer_gain = hooks.steer_gain
        self.recoverer = hooks.recoverer if hooks.recovery is not None else None
        self.recovery = hooks.recovery
        self.is_free = hooks.is_free
        self.on_link_lost = on_link_lost
        self.contact = contact
        self.position = position
        self.pose_source = pose_source
        self.clock = clock
        self.params = params
        self.step_checker = step_checker
        self.turn_checker = turn_checker
        self.listeners = list(listeners)
        self.period_s = 1.0 / params.control_hz
        self._stop = threading.Event()
        self._next_tick_s: float | None = None
        self._visit = -1
        self._iterations = 0
        self._estimate: PoseEstimate | None = None
        self._estimate_odometry: Odometry | None = None
        self._leg_target: Waypoint | None = None
        self.overruns = 0
        #: the result so far (also after a SafetyStopError)
        self.result = NavResult()

    # -- public ---------------------------------------------------------------------------------
    def request_stop(self) -> None:
        self._stop.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def run(self, waypoints: Iterable[Waypoint]) -> NavResult:
        """Visit ``waypoints`` in order. Returns normally when the route is done (some waypoints
        may have been given up) or a stop was requested; raises :class:`SafetyStopError` when
        it stopped for safety. The base is zeroed on every exit."""
        result = self.result = NavResult(t_start_s=self.clock.monotonic())
        try:
            for visit, waypoint in enumerate(waypoints):
                result.waypoints.append(self._visit_one(visit, waypoint))
        except StopRequested:
            result.stopped = "stop requested"
            log.info("nav.stop_requested", visit=self._visit)
        except SafetyStopError as exc:
            result.stopped = f"safety stop: {exc}"
            raise
        finally:
            self._zero()
            result.t_end_s = self.clock.monotonic()
        return result

    # -- Algorithm 1 ----------------------------------------------------------------------------
    def _visit_one(self, visit: int, waypoint: Waypoint) -> WaypointResult:
        self._visit = visit
        t_start_s = self.clock.monotonic()
        for listener in self.listeners:
            listener.on_waypoint(visit, waypoint, "start", t_start_s)
        log.info("nav.waypoint_start", visit=visit, x_m=waypoint.x_m, y_m=waypoint.y_m)
        self._iterations = 0
        while True:
            try:
                self.reach(waypoint, t_start_s)
                reached, reason = True, ""
            except GiveUp as exc:
                reached, reason = False, exc.reason
                self._halt()
            except BaseLinkLostError:
                if self.on_link_lost is None:
                    raise
                self._zero()
                self.on_link_lost()  # back (same device), or it raised
                self._next_tick_s = None  # the wait was no overrun
                if self.contact is not None:  # its windows span the outage: start afresh
                    self.contact.reset(self.clock.monotonic())
                log.info("nav.waypoint_resume", visit=visit)
                continue  # this waypoint again, from a new estimate on fresh odometry
            break
        iterations = self._iterations
        t_end_s = self.clock.monotonic()
        event = "reached" if reached else "given_up"
        for listener in self.listeners:
            listener.on_waypoint(visit, waypoint, event, t_end_s)
        log.info(f"nav.waypoint_{event}", visit=visit, iterations=iterations, reason=reason,
                 duration_s=round(t_end_s - t_start_s, 2))
        return WaypointResult(visit, waypoint, reached, iterations, t_start_s, t_end_s, reason)

    # -- extension points (a subclass changes what is driven to, not how: huskyloc.nav.follow)
    def reach(self, waypoint: Waypoint, t_start_s: float) -> None:
        """Get within T_d of ``waypoint``, or raise :class:`GiveUp`: the paper drives straight
        to it (:meth:`drive_to`)."""
        self.drive_to(waypoint, t_start_s)

    def step_refused(self) -> None:
        """Called when the map check refused a step, before Algorithm 1 re-estimates (the
        paper's loop counts it and gives up after ``max_blocked_steps``)."""

    def estimate_taken(self, estimate: PoseEstimate, predicted: Pose2D | None) -> None:
        """Called after each estimate at rest, with the belief just before it (the last
        estimate moved on by odometry; None before the first). Raising here abandons the leg."""

    # -- Algorithm 1 to one target --------------------------------------------------------------
    def drive_to(self, target: Waypoint, t_start_s: float) -> None:
        """Algorithm 1's loop to ``target`` with the current :attr:`params`; ``t_start_s`` is
        when the waypoint began (its timeout)."""
        waypoint = target
        p = self.params
        self._leg_target = waypoint
        pose = self.estimate_pose(waypoint)
        iterations = blocked = 0
        while distance_m(pose.x_m, pose.y_m, waypoint.x_m, waypoint.y_m) > p.distance_tolerance_m:
            iterations += 1
            self._iterations = iterations
            self._check_budget(iterations, t_start_s)
            heading_rad = heading_to(pose.x_m, pose.y_m, waypoint.x_m, waypoint.y_m)
            rotations = 0
            moved_off = False
            while abs(angle_diff(heading_rad, pose.yaw_rad)) > p.angle_tolerance_rad:
                self._check_budget(iterations, t_start_s)
                rotations += 1
                if rotations > p.max_rotations:
                    # a yaw estimate noisier than T_a never lets the paper's inner loop end
                    raise GiveUp(f"heading not within T_a after {p.max_rotations} rotations")
                turn_rad = angle_diff(heading_rad, pose.yaw_rad)
                if not self._turn_free(pose, turn_rad):  # no room to turn here: step on to where there is
                    self._move_off(pose, heading_rad)
                    moved_off = True
                    break
                self._motion(self._rotate_by, turn_rad)
                pose = self.estimate_pose(waypoint)
            if moved_off:
                pose = self.estimate_pose(waypoint)
                continue
            step_m = self.step_length_m(pose, min(distance_m(pose.x_m, pose.y_m, waypoint.x_m, waypoint.y_m),
                                                  p.step_m))
            if step_m <= 0.0:
                self.step_refused()
                blocked += 1
                if blocked >= p.max_blocked_steps:
                    raise GiveUp(f"step blocked on the map {blocked} times")
            else:
                self._motion(self._drive, step_m)
            pose = self.estimate_pose(waypoint)

    def turn_refused(self, pose: PoseEstimate, turn_rad: float) -> None:
        """Called (and must raise) when the footprint cannot turn by ``turn_rad`` at ``pose``,
        nor after any free straight move back or ahead: the paper's loop gives the target up."""
        raise GiveUp(f"no room to turn {math.degrees(turn_rad):.0f} deg at ({pose.x_m:.2f}, {pose.y_m:.2f})")

    def _turn_free(self, pose: PoseEstimate, turn_rad: float) -> bool:
        if self.turn_checker is None or self.turn_checker.turn_free(pose.x_m, pose.y_m, pose.yaw_rad, turn_rad):
            return True
        log.info("nav.turn_refused", x_m=round(pose.x_m, 3), y_m=round(pose.y_m, 3),
                 turn_deg=round(math.degrees(turn_rad), 1), reason="the footprint's sweep meets the map")
        return False

    def _move_off(self, pose: PoseEstimate, heading_rad: float) -> None:
        """Drive the shortest free straight move along the current heading (in
        ``MOVE_OFF_STEP_M`` increments, up to the step length; back before ahead at each
        length) after which the turn towards ``heading_rad`` is free; else
        :meth:`turn_refused`. A robot that stepped past furniture and must turn with a corner
        beside it backs out the way it came, which the true robot has just driven through
        whatever the estimate's error, or moves on until the corner clears it."""
        assert self.turn_checker is not None
        turn_rad = angle_diff(heading_rad, pose.yaw_rad)
        count = max(1, int(self.params.step_m / MOVE_OFF_STEP_M + 1e-9))
        open_ways = {1.0: True, -1.0: True}
        for k in range(1, count + 1):
            for way in (-1.0, 1.0):
                move_m = way * k * MOVE_OFF_STEP_M
                if not open_ways[way]:
                    continue
                if not self.step_free(pose, move_m):
                    open_ways[way] = False  # no further that way either
                    continue
                x_m = pose.x_m + move_m * math.cos(pose.yaw_rad)
                y_m = pose.y_m + move_m * math.sin(pose.yaw_rad)
                if self.turn_checker.turn_free(x_m, y_m, pose.yaw_rad, turn_rad):
                    log.info("nav.move_off", x_m=round(pose.x_m, 3), y_m=round(pose.y_m, 3), move_m=round(move_m, 3),
                             reason="no room to turn here")
                    self._motion(self._drive, move_m)
                    return
        self.turn_refused(pose, turn_rad)

    def step_length_m(self, pose: PoseEstimate, step_m: float) -> float:
        """How far to step from ``pose`` along its heading when Algorithm 1 asks for ``step_m``;
        0 refuses the step. The paper's loop takes the whole step or, when the map check refuses
        it, none."""
        return 0.0 if self._step_blocked(pose, step_m) else step_m

    def _check_budget(self, iterations: int, t_start_s: float) -> None:
        if iterations > self.params.max_iterations:
            raise GiveUp(f"more than {self.params.max_iterations} iterations")
        if self.clock.monotonic() - t_start_s > self.params.waypoint_timeout_s:
            raise GiveUp(f"waypoint timeout ({self.params.waypoint_timeout_s:.0f} s)")

    def step_free(self, pose: PoseEstimate, step_m: float) -> bool:
        """Does the map check let the robot go ``step_m`` from ``pose`` along its heading?"""
        if self.step_checker is None:
            return True
        x1 = pose.x_m + step_m * math.cos(pose.yaw_rad)
        y1 = pose.y_m + step_m * math.sin(pose.yaw_rad)
        return self.step_checker.segment_free(pose.x_m, pose.y_m, x1, y1)

    def _step_blocked(self, pose: PoseEstimate, step_m: float) -> bool:
        if self.step_free(pose, step_m):
            return False
        x1 = pose.x_m + step_m * math.cos(pose.yaw_rad)
        y1 = pose.y_m + step_m * math.sin(pose.yaw_rad)
        log.warning("nav.step_refused", x0_m=round(pose.x_m, 3), y0_m=round(pose.y_m, 3),
                    x1_m=round(x1, 3), y1_m=round(y1, 3), reason="occupied or unknown cells")
        return True

    # -- motion by odometry ---------------------------------------------------------------------
    def _motion(self, move: Callable[[float], None], amount: float) -> None:
        """Run a motion primitive; odometry going stale abandons it (stopped) for a re-estimate."""
        self._wait_for_odometry()
        try:
            move(amount)
        except _StepCutShort:
            pass  # stopped below; the loop re-estimates at rest
        except _OdometryLost:
            log.warning("nav.odometry_stale", visit=self._visit,
                        max_age_s=self.params.max_odometry_age_s)
        except BaseException:
            self._zero()  # no settling ticks: they must not mask the error with another one
            raise
        self._halt()

    def _rotate_by(self, angle_rad: float) -> None:
        """Rotate in place until the odometric rotation is within T_a of ``angle_rad``."""
        p = self.params
        previous = self._odometry()
        turned_rad = 0.0
        deadline_s = self.clock.monotonic() + abs(angle_rad) / p.angular_radps * 3.0 + 2.0
        while True:
            odom = self._odometry()
            turned_rad += angle_diff(odom.yaw_rad, previous.yaw_rad)  # accumulate: no wrap jumps
            previous = odom
            remaining_rad = angle_rad - turned_rad
            if abs(remaining_rad) <= p.angle_tolerance_rad:
                return
            if self.clock.monotonic() > deadline_s:
                self._stall("rotation", f"turned {math.degrees(turned_rad):.1f} of "
                                        f"{math.degrees(angle_rad):.1f} deg")
            self._command("rotate", 0.0, math.copysign(p.angular_radps, remaining_rad), odom)

    def _drive(self, distance_target_m: float) -> None:
        """Drive straight until the odometric distance reaches ``distance_target_m`` (steering
        from the belief once a tracked estimate came in: module doc); a negative distance
        reverses (only to make room to turn: no tracking, no steering)."""
        p = self.params
        if distance_target_m < 0.0:
            self._reverse(-distance_target_m)
            return
        start = self._odometry()
        # stop half a tick early: the mean stopping error is then about zero
        early_m = 0.5 * p.linear_mps * self.period_s
        deadline_s = self.clock.monotonic() + distance_target_m / p.linear_mps * 3.0 + 2.0
        steering = False
        while True:
            odom = self._odometry()
            travelled_m = distance_m(start.x_m, start.y_m, odom.x_m, odom.y_m)
            if travelled_m >= distance_target_m - early_m:
                return
            if self.tracker is not None and self._track(odom, distance_target_m - travelled_m):
                steering = self.steer_gain > 0.0
            if self.clock.monotonic() > deadline_s:
                self._stall("drive", f"travelled {travelled_m:.2f} of {distance_target_m:.2f} m")
            angular = self._steer(odom) if steering else None
            if angular is None:  # optional heading hold on the odometric yaw (the paper: none, gain 0)
                angular = p.heading_hold_gain * angle_diff(start.yaw_rad, odom.yaw_rad)
            angular = max(-p.angular_radps, min(p.angular_radps, angular))
            self._command("drive", p.linear_mps, angular, odom)

    def _reverse(self, distance_target_m: float) -> None:
        p = self.params
        start = self._odometry()
        early_m = 0.5 * p.linear_mps * self.period_s
        deadline_s = self.clock.monotonic() + distance_target_m / p.linear_mps * 3.0 + 2.0
        while True:
            odom = self._odometry()
            travelled_m = distance_m(start.x_m, start.y_m, odom.x_m, odom.y_m)
            if travelled_m >= distance_target_m - early_m:
                return
            if self.clock.monotonic() > deadline_s:
                self._stall("reverse", f"travelled {travelled_m:.2f} of {distance_target_m:.2f} m")
            self._command("drive", -p.linear_mps, 0.0, odom)

    def _track(self, odom: Odometry, remaining_m: float) -> bool:
        """One tick of estimating while driving; True once an estimate was accepted. Raises
        :class:`_StepCutShort` when the rest of the step, from the new belief, leaves the
        corridor."""
        assert self.tracker is not None
        tracked = self.tracker.track(odom)
        if tracked is None:
            return False
        self._estimate, self._estimate_odometry = tracked, odom
        target = self._leg_target
        d_m = distance_m(tracked.x_m, tracked.y_m, target.x_m, target.y_m) if target is not None else 0.0
        for listener in self.listeners:
            listener.on_estimate(self._visit, tracked, d_m)
        if not tracked.measurement_accepted:
            return False
        if self.step_checker is not None and remaining_m > 0.0:
            x1 = tracked.x_m + remaining_m * math.cos(tracked.yaw_rad)
            y1 = tracked.y_m + remaining_m * math.sin(tracked.yaw_rad)
            if not self.step_checker.segment_free(tracked.x_m, tracked.y_m, x1, y1):
                log.info("nav.step_cut_short", x_m=round(tracked.x_m, 3), y_m=round(tracked.y_m, 3),
                         remaining_m=round(remaining_m, 3), reason="the rest of the step leaves the corridor")
                raise _StepCutShort()
        return True

    def _steer(self, odom: Odometry) -> float | None:
        """Angular rate towards the leg's end from the belief; None near it (the heading to a
        point beside the robot swings) or without a belief."""
        belief, target = self._belief(odom), self._leg_target
        if belief is None or target is None:
            return None
        if distance_m(belief.x_m, belief.y_m, target.x_m, target.y_m) < max(0.5, self.params.distance_tolerance_m):
            return None
        error_rad = angle_diff(heading_to(belief.x_m, belief.y_m, target.x_m, target.y_m), belief.yaw_rad)
        return self.steer_gain * error_rad

    def _stall(self, what: str, detail: str) -> None:
        self._zero()
        raise SafetyStopError(f"{what} did not complete in time ({detail}); the base may be stuck")

    # -- estimate pose --------------------------------------------------------------------------
    def estimate_pose(self, waypoint: Waypoint) -> PoseEstimate:
        """Algorithm 1's "estimate pose": the base is stopped; a stale or missing pose keeps it
        stopped and is retried until ``pose_timeout_s``, then it is a safety stop. Then
        :meth:`estimate_taken` is told."""
        p = self.params
        predicted = self._belief(self._odometry_or_none())
        t_begin_s = self.clock.monotonic()
        while True:
            self._check_safety()
            estimate = self.pose_source.estimate(t_begin_s)
            now_s = self.clock.monotonic()
            if estimate is not None and now_s - estimate.t_mono_s <= p.max_pose_age_s:
                break
            self._zero()
            age = None if estimate is None else round(now_s - estimate.t_mono_s, 3)
            log.warning("nav.pose_stale", source=self.pose_source.name, age_s=age)
            if now_s - t_begin_s > p.pose_timeout_s:
                raise SafetyStopError(f"no fresh pose from {self.pose_source.name} for "
                                      f"{now_s - t_begin_s:.1f} s (stale or stalled)")
            self._tick("wait_pose", 0.0, 0.0, self._odometry_or_none())
        if self.recoverer is not None:
            lost = self.recoverer.lost_reason()
            if lost is not None:
                estimate = self._recover(lost)
        self._estimate = estimate
        self._estimate_odometry = self._odometry_or_none()
        d_m = distance_m(estimate.x_m, estimate.y_m, waypoint.x_m, waypoint.y_m)
        log.debug("nav.estimate", source=estimate.source, x_m=round(estimate.x_m, 3),
                  y_m=round(estimate.y_m, 3), yaw_deg=round(math.degrees(estimate.yaw_rad), 1),
                  distance_m=round(d_m, 3))
        for listener in self.listeners:
            listener.on_estimate(self._visit, estimate, d_m)
        self.estimate_taken(estimate, predicted)
        return estimate

    def _recover(self, reason: str) -> PoseEstimate:
        """Turn in place collecting raw measurements until they agree (module doc)."""
        assert self.recoverer is not None and self.recovery is not None
        rp = self.recovery
        log.warning("nav.lost", visit=self._visit, reason=reason)
        record: dict[str, Any] = {"visit": self._visit, "reason": reason, "attempts": 0, "recovered": False}
        self.result.recoveries.append(record)
        turn_rad = 2.0 * math.pi / rp.views
        last = "no view"
        for attempt in range(1, rp.max_attempts + 1):
            record["attempts"] = attempt
            views: list[tuple[PoseEstimate, Odometry]] = []
            for view in range(rp.views):
                if view:
                    self._motion(self._rotate_by, turn_rad)
                self._check_safety()
                z = self.recoverer.observe(self.clock.monotonic())
                odom = self._odometry_or_none()
                if z is not None and odom is not None:
                    views.append((z, odom))
            now = self._odometry_or_none()
            if now is None or not views:
                last = "no measurement with fresh odometry"
                continue
            # every view moved on by the odometry since its frame: all estimate the pose now
            poses = [propagate(z.pose, relative_motion(o.pose, now.pose), now.t_mono_s) for z, o in views]
            agreed = consensus(poses, rp, self.is_free)
            record.update(votes=agreed.votes, views=agreed.views, spread_m=round(agreed.spread_m, 3))
            log.info("nav.recovery_turn", visit=self._visit, attempt=attempt, votes=agreed.votes,
                     views=agreed.views, agreed=agreed.pose is not None)
            if agreed.pose is not None:
                record["recovered"] = True
                return self.recoverer.reinitialise(PoseEstimate(agreed.pose, "localiser"), now)
            last = f"best agreement {agreed.votes} of {agreed.views} views, {rp.min_votes} needed"
        self._zero()
        raise SafetyStopError(f"lost ({reason}); no consensus after {rp.max_attempts} turns in place ({last})")

    # -- ticks and safety -----------------------------------------------------------------------
    def _halt(self) -> None:
        """Zero the base and let it settle (the paper estimates with the robot at rest)."""
        self._zero()
        t_end_s = self.clock.monotonic() + self.params.settle_s
        while self.clock.monotonic() < t_end_s:
            self._tick("settle", 0.0, 0.0, self._odometry_or_none())

    def _command(self, phase: Phase, linear_mps: float, angular_radps: float, odom: Odometry) -> None:
        try:
            self.base.set_velocity(linear_mps, angular_radps)
        except EStopLatchedError as exc:  # latched between our check and this command
            self._zero()
            raise SafetyStopError(f"base cannot move: estop_latched ({self.base.estop_reason})") from exc
        self._tick(phase, linear_mps, angular_radps, odom)

    def _tick(self, phase: Phase, linear_mps: float, angular_radps: float, odom: Odometry | None) -> None:
        sample = TickSample(self.clock.monotonic(), phase, self._visit, odom, linear_mps,
                            angular_radps, self._belief(odom))
        for listener in self.listeners:
            listener.on_tick(sample)
        self._sleep_to_next_tick()
        self._check_safety()

    def _sleep_to_next_tick(self) -> None:
        now_s = self.clock.monotonic()
        if self._next_tick_s is None or now_s - self._next_tick_s > self.period_s:
            if self._next_tick_s is not None:
                self.overruns += 1
            self._next_tick_s = now_s
        self._next_tick_s += self.period_s
        self.clock.sleep(max(0.0, self._next_tick_s - now_s))

    def _belief(self, odom: Odometry | None) -> Pose2D | None:
        if self._estimate is None:
            return None
        if odom is None or self._estimate_odometry is None:
            return self._estimate.pose
        motion = relative_motion(self._estimate_odometry.pose, odom.pose)
        return propagate(self._estimate.pose, motion, odom.t_mono_s)

    def _check_contact(self) -> None:
        if self.contact is None:
            return
        position = self.position() if self.position is not None else None
        event = self.contact.update(self.clock.monotonic(), self.base.current_command(), self._odometry_or_none(),
                                    position, self.base.motor_currents_a())
        if event is not None:
            log.error("nav.contact", evidence=event.evidence, visit=self._visit, **event.detail)
            self.base.request_estop("collision")

    def _check_safety(self) -> None:
        self._check_contact()
        status = self.base.status()
        if status.collision and not self.base.estop_latched:
            self.base.request_estop("collision")
        if self.base.estop_latched or not status.ok_to_move:
            self._zero()
            flags = {"estop": status.estop, "estop_latched": self.base.estop_latched,
                     "lockout": status.lockout, "no_battery": status.no_battery,
                     "disconnected": not status.connected}
            reasons = ", ".join(name for name, on in flags.items() if on)
            message = f"base cannot move: {reasons} ({self.base.estop_reason or 'reported by the base'})"
            if reasons == "disconnected":  # only the link: the daemon may wait for it (reconnect grace)
                raise BaseLinkLostError(message)
            raise SafetyStopError(message)
        if self._stop.is_set():  # after the safety checks: a safety stop is never reported as a clean one
            self._zero()
            raise StopRequested()

    def _wait_for_odometry(self) -> None:
        """Before a motion: fresh odometry within ``pose_timeout_s`` (base stopped) or a safety stop."""
        t_begin_s = self.clock.monotonic()
        while self._odometry_or_none() is None:
            self._zero()
            if self.clock.monotonic() - t_begin_s > self.params.pose_timeout_s:
                raise SafetyStopError(f"odometry stale for {self.params.pose_timeout_s:.1f} s")
            self._tick("wait_pose", 0.0, 0.0, None)

    def _odometry(self) -> Odometry:
        odom = self.base.odometry_fresh(self.params.max_odometry_age_s)
        if odom is None:
            self._zero()
            raise _OdometryLost()
        return odom

    def _odometry_or_none(self) -> Odometry | None:
        return self.base.odometry_fresh(self.params.max_odometry_age_s)

    def _zero(self) -> None:
        try:
            self.base.stop()
        except Exception:  # the stop must not mask the original error; the base times out anyway
            log.exception("nav.stop_failed")
