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

Motion is measured by wheel odometry only (:class:`~huskyloc.nav.motion.OdometryMotion`, which
also runs every tick's safety checks: the stop request, the e-stop/collision flags, a contact,
the odometry's age); the pose source (localiser, beacon or fused) is consulted only at the
estimate steps, with the base stopped and settled. Around the paper's loop this controller adds
only safety (DESIGN.md §8): a stale pose stops the base and is waited for up to
``pose_timeout_s``; a step whose corridor is not free on the map is refused; a turn whose sweep
of the base's rectangle is not free (``turn_checker``, :mod:`huskyloc.safety.turning`) is not
made: the robot first backs or moves straight to where it is free (:meth:`Navigator._room_to_turn`),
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
  ``max_attempts`` turns without one it is a safety stop (exit 3) saying why. The turn is
  checked on the map like Algorithm 1's (a straight move first where it is not free there; a
  safety stop where no move makes it free).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import structlog

from drivers.clock import Clock
from drivers.contracts import Base
from drivers.geometry import Pose2D, angle_diff, distance_m, heading_to, propagate, relative_motion, wrap_angle
from drivers.types import Odometry
from huskyloc.errors import SafetyStopError
from huskyloc.nav.motion import NavParams, OdometryMotion, StepCutShort, StopRequested
from huskyloc.nav.recovery import RecoveryParams, consensus
from huskyloc.nav.types import (
    NavListener,
    PoseEstimate,
    PoseSource,
    RecoveringPoseSource,
    StepChecker,
    TrackingPoseSource,
    TurnChecker,
    Waypoint,
)
from huskyloc.reconnect import BaseLinkLostError
from huskyloc.safety import ContactDetector, PositionSample

__all__ = ["GiveUp", "NavParams", "NavResult", "Navigator", "SourceHooks", "StopRequested", "WaypointResult"]

log = structlog.get_logger(__name__)

#: the increment of a straight move made when there is no room to turn (:meth:`Navigator._room_to_turn`)
MOVE_OFF_STEP_M = 0.1
#: the part turns tried before a move, when no straight move alone makes room (:meth:`Navigator._escape`)
ESCAPE_TURN_STEP_RAD = math.radians(10.0)
ESCAPE_MAX_TURN_RAD = math.radians(90.0)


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


class GiveUp(Exception):  # noqa: N818 - control flow, not an error
    """Raised by a waypoint's strategy (:meth:`Navigator.reach`) to give the waypoint up; the
    base is stopped and the route goes on with the next one."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Navigator(OdometryMotion):
    """Drives ``base`` through waypoints with Algorithm 1, moving by :class:`OdometryMotion`.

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
        super().__init__(base, clock, params, listeners=listeners, contact=contact, position=position)
        hooks = hooks or SourceHooks()
        self.tracker = hooks.tracker
        self.steer_gain = hooks.steer_gain
        self.recoverer = hooks.recoverer if hooks.recovery is not None else None
        self.recovery = hooks.recovery
        self.is_free = hooks.is_free
        self.on_link_lost = on_link_lost
        self.pose_source = pose_source
        self.step_checker = step_checker
        self.turn_checker = turn_checker
        self._iterations = 0
        self._estimate: PoseEstimate | None = None
        self._estimate_odometry: Odometry | None = None
        self._leg_target: Waypoint | None = None
        self._steering = False
        self._recovering = False
        #: the result so far (also after a SafetyStopError)
        self.result = NavResult()

    # -- public ---------------------------------------------------------------------------------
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

    def moved_off(self, estimate: PoseEstimate) -> None:
        """Called after a straight move made to find room to turn, with the estimate after it
        (the paper's loop aims from there; a planned one replans: the robot left its path)."""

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
                self.moved_off(pose)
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
        """Make the straight move after which the turn towards ``heading_rad`` is free
        (:meth:`_room_to_turn`), or else a part turn and such a move (:meth:`_escape`), or else
        :meth:`turn_refused`."""
        turn_rad = angle_diff(heading_rad, pose.yaw_rad)
        where = {"x_m": round(pose.x_m, 3), "y_m": round(pose.y_m, 3)}
        move_m = self._room_to_turn(pose, turn_rad)
        if move_m is not None:
            log.info("nav.move_off", **where, move_m=round(move_m, 3), reason="no room to turn here")
            self._motion(self._drive, move_m)
            return
        escape = self._escape(pose, heading_rad)
        if escape is None:
            self.turn_refused(pose, turn_rad)
            return
        first_rad, move_m = escape
        log.info("nav.move_off", **where, turn_first_deg=round(math.degrees(first_rad), 1), move_m=round(move_m, 3),
                 reason="no room to turn here, nor after a straight move")
        self._motion(self._rotate_by, first_rad)
        self._motion(self._drive, move_m)

    def _escape(self, pose: PoseEstimate, heading_rad: float) -> tuple[float, float] | None:
        """A part turn that is free here (``ESCAPE_TURN_STEP_RAD`` at a time, either way, up to a
        quarter turn; the turn's own way first) and a free straight move along the new heading
        after which the rest of the turn towards ``heading_rad`` is free: (part turn, move), or
        None. A robot beside a corner with the corner by its rear flank cannot turn away from it
        in place (the rear swings into it), nor make room along its heading when something
        stands ahead; a few degrees the other way and a move back can."""
        assert self.turn_checker is not None
        way = 1.0 if angle_diff(heading_rad, pose.yaw_rad) >= 0.0 else -1.0
        count = max(1, round(ESCAPE_MAX_TURN_RAD / ESCAPE_TURN_STEP_RAD))
        open_ways = {way: True, -way: True}
        for k in range(1, count + 1):
            for sign in (way, -way):
                first_rad = sign * k * ESCAPE_TURN_STEP_RAD
                if not open_ways[sign]:
                    continue
                if not self.turn_checker.turn_free(pose.x_m, pose.y_m, pose.yaw_rad, first_rad):
                    open_ways[sign] = False  # a larger part turn that way sweeps this one too
                    continue
                turned = PoseEstimate(Pose2D(pose.x_m, pose.y_m, wrap_angle(pose.yaw_rad + first_rad), pose.t_mono_s),
                                      pose.source)
                move_m = self._room_to_turn(turned, angle_diff(heading_rad, turned.yaw_rad))
                if move_m is not None:
                    return first_rad, move_m
        return None

    def _room_to_turn(self, pose: PoseEstimate, turn_rad: float) -> float | None:
        """The shortest free straight move along ``pose``'s heading (in ``MOVE_OFF_STEP_M``
        increments, up to the step length; back before ahead at each length) after which the
        turn by ``turn_rad`` is free; None when there is none. A robot that stepped past
        furniture and must turn with a corner beside it backs out the way it came, which the
        true robot has just driven through whatever the estimate's error, or moves on until the
        corner clears it."""
        assert self.turn_checker is not None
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
                    return move_m
        return None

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
        return self._move_free(pose.x_m, pose.y_m, pose.yaw_rad, step_m)

    def _move_free(self, x_m: float, y_m: float, yaw_rad: float, distance_m: float) -> bool:
        """The corridor (the centre's clearance: the body's sides) and, with a ``turn_checker``,
        the body at the move's end (its leading end, which the corridor's disc does not reach)."""
        if self.step_checker is not None:
            x1_m, y1_m = x_m + distance_m * math.cos(yaw_rad), y_m + distance_m * math.sin(yaw_rad)
            if not self.step_checker.segment_free(x_m, y_m, x1_m, y1_m):
                return False
        return self.turn_checker is None or self.turn_checker.move_free(x_m, y_m, yaw_rad, distance_m)

    def _step_blocked(self, pose: PoseEstimate, step_m: float) -> bool:
        if self.step_free(pose, step_m):
            return False
        x1 = pose.x_m + step_m * math.cos(pose.yaw_rad)
        y1 = pose.y_m + step_m * math.sin(pose.yaw_rad)
        log.warning("nav.step_refused", x0_m=round(pose.x_m, 3), y0_m=round(pose.y_m, 3),
                    x1_m=round(x1, 3), y1_m=round(y1, 3), reason="occupied or unknown cells")
        return True

    # -- estimates while driving (OdometryMotion's hooks) -----------------------------------------
    def _drive_started(self) -> None:
        self._steering = False

    def _drive_tick(self, odom: Odometry, remaining_m: float) -> float | None:
        """Estimate while driving (``tracker``); once an estimate of this step was accepted,
        steer towards the leg's end from the belief."""
        if self.tracker is not None and not self._recovering and self._track(odom, remaining_m):
            self._steering = self.steer_gain > 0.0
        return self._steer(odom) if self._steering else None

    def _track(self, odom: Odometry, remaining_m: float) -> bool:
        """One tick of estimating while driving; True once an estimate was accepted. Raises
        :class:`StepCutShort` when the rest of the step, from the new belief, is not free."""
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
        if remaining_m > 0.0 and not self._move_free(tracked.x_m, tracked.y_m, tracked.yaw_rad, remaining_m):
            log.info("nav.step_cut_short", x_m=round(tracked.x_m, 3), y_m=round(tracked.y_m, 3),
                     remaining_m=round(remaining_m, 3), reason="the rest of the step is not free on the map")
            raise StepCutShort()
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
                estimate = self._recover(estimate, lost)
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

    def _recover(self, estimate: PoseEstimate, reason: str) -> PoseEstimate:
        """Turn in place collecting raw measurements until they agree (module doc); ``estimate``
        is the lost source's own."""
        log.warning("nav.lost", visit=self._visit, reason=reason)
        record: dict[str, Any] = {"visit": self._visit, "reason": reason, "attempts": 0, "recovered": False}
        self.result.recoveries.append(record)
        self._recovering = True
        try:
            self._room_to_recover(estimate, reason, record)
            return self._recovery_turns(reason, record)
        finally:
            self._recovering = False

    def _room_to_recover(self, estimate: PoseEstimate, reason: str, record: dict[str, Any]) -> None:
        """Before the recovery's turns: their sweep free on the map at the source's estimate,
        or first the straight move that makes it so (:meth:`_room_to_turn`, as for Algorithm
        1's turns); neither is a safety stop, the base stopped. Turns past half a turn sweep
        the whole disc of the base's half-diagonal, so one check covers every attempt's turns.
        An estimate where the robot cannot stand says nothing of the room around it: the turn
        is then made unchecked, the contact detector watching it as it watches every tick."""
        if self.turn_checker is None:
            return
        assert self.recovery is not None
        sweep_rad = 2.0 * math.pi * (self.recovery.views - 1) / self.recovery.views
        where = {"x_m": round(estimate.x_m, 3), "y_m": round(estimate.y_m, 3)}
        if self.is_free is not None and not self.is_free(estimate.x_m, estimate.y_m):
            log.warning("nav.recovery_turn_unchecked", visit=self._visit, **where,
                        reason="the estimate stands where the robot cannot")
            return
        if self.turn_checker.turn_free(estimate.x_m, estimate.y_m, estimate.yaw_rad, sweep_rad):
            return
        move_m = self._room_to_turn(estimate, sweep_rad)
        if move_m is None:
            self._zero()
            raise SafetyStopError(f"lost ({reason}); no room on the map to turn in place at "
                                  f"({estimate.x_m:.2f}, {estimate.y_m:.2f}) nor after a straight move")
        log.info("nav.move_off", visit=self._visit, **where, move_m=round(move_m, 3),
                 reason="no room for the recovery turn")
        record["move_off_m"] = round(move_m, 3)
        self._motion(self._drive, move_m)

    def _recovery_turns(self, reason: str, record: dict[str, Any]) -> PoseEstimate:
        assert self.recoverer is not None and self.recovery is not None
        rp = self.recovery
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

    def _belief(self, odom: Odometry | None) -> Pose2D | None:
        if self._estimate is None:
            return None
        if odom is None or self._estimate_odometry is None:
            return self._estimate.pose
        motion = relative_motion(self._estimate_odometry.pose, odom.pose)
        return propagate(self._estimate.pose, motion, odom.t_mono_s)
