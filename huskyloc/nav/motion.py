"""Motion by wheel odometry at control rate, with the safety checks of every tick (DESIGN.md §8).

:class:`OdometryMotion` is what the navigator (:mod:`huskyloc.nav.algorithm`) moves the base
with: a turn in place by an odometric angle, a straight move (ahead or back) by an odometric
distance, and the stop-and-settle between them. It owns the control loop's clock: every tick
it sends one command, tells the listeners, sleeps to the next tick and checks, in this order,
a contact (:class:`~huskyloc.safety.ContactDetector`), the base's e-stop/collision/lockout
flags, and the stop request. Odometry older than ``max_odometry_age_s`` abandons a motion (base
zeroed) for a re-estimate; a motion that does not complete in three times its nominal duration
plus 2 s is a safety stop (the base may be stuck). The base is zeroed on every way out of a
motion that is not a normal return.

What the motion is for (the target, the belief drawn in the live view, steering from estimates
while driving) is the subclass's: :meth:`OdometryMotion._belief` and
:meth:`OdometryMotion._drive_tick`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import structlog

from drivers.clock import Clock
from drivers.contracts import Base
from drivers.errors import EStopLatchedError
from drivers.geometry import Pose2D, angle_diff, distance_m
from drivers.types import Odometry
from huskyloc.config import NavConfig
from huskyloc.errors import SafetyStopError
from huskyloc.nav.types import NavListener, Phase, TickSample
from huskyloc.reconnect import BaseLinkLostError
from huskyloc.safety import ContactDetector, PositionSample

__all__ = ["NavParams", "OdometryMotion", "StepCutShort", "StopRequested"]

log = structlog.get_logger(__name__)


class StopRequested(Exception):  # noqa: N818 - a control-flow signal, not an error
    """An orderly stop was requested (SIGTERM/SIGINT); the base has been zeroed."""


class StepCutShort(Exception):  # noqa: N818 - control flow within the navigator
    """Raised by :meth:`OdometryMotion._drive_tick` to end a straight move where it is (the
    base is then halted as after any motion)."""


class _OdometryLost(Exception):  # noqa: N818 - internal control flow
    """Odometry went stale during a motion; the motion is abandoned and the pose re-estimated."""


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


class OdometryMotion:
    """Turns and straight moves of ``base`` by odometry, one command per tick of
    ``params.control_hz`` on ``clock`` (module doc). :meth:`request_stop` may be called from any
    thread (a signal handler) and takes effect within one tick."""

    def __init__(self, base: Base, clock: Clock, params: NavParams, *, listeners: Sequence[NavListener] = (),
                 contact: ContactDetector | None = None,
                 position: Callable[[], PositionSample | None] | None = None):
        """``contact``: the contact detector fed every tick (None: none; the daemon always
        passes one); ``position``: the beacon's latest position for its position evidence."""
        self.base = base
        self.clock = clock
        self.params = params
        self.contact = contact
        self.position = position
        self.listeners = list(listeners)
        self.period_s = 1.0 / params.control_hz
        self._stop = threading.Event()
        self._next_tick_s: float | None = None
        #: the waypoint visit the ticks belong to (-1 before the first)
        self._visit = -1
        #: ticks that started later than one period after the previous one
        self.overruns = 0

    def request_stop(self) -> None:
        self._stop.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    # -- what the motion is for (the subclass's) ------------------------------------------------
    def _belief(self, odom: Odometry | None) -> Pose2D | None:
        """Where the robot is believed to be at ``odom`` (drawn with each tick; None: unknown)."""
        return None

    def _drive_started(self) -> None:
        """Called as a straight move ahead begins (before its first :meth:`_drive_tick`)."""

    def _drive_tick(self, odom: Odometry, remaining_m: float) -> float | None:
        """Each tick of a straight move ahead, ``remaining_m`` before its end: the angular rate
        to command (None: hold the odometric heading, ``heading_hold_gain``). May raise
        :class:`StepCutShort`."""
        return None

    # -- motion primitives ----------------------------------------------------------------------
    def _motion(self, move: Callable[[float], None], amount: float) -> None:
        """Run a motion primitive; odometry going stale abandons it (stopped) for a re-estimate."""
        self._wait_for_odometry()
        try:
            move(amount)
        except StepCutShort:
            pass  # stopped below; the caller re-estimates at rest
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
        """Drive straight until the odometric distance reaches ``|distance_target_m|``; a
        negative distance reverses. Ahead, :meth:`_drive_tick` may steer or end the move; back
        (only ever to make room to turn, along the way just driven) it holds the heading."""
        p = self.params
        ahead = distance_target_m >= 0.0
        length_m = abs(distance_target_m)
        start = self._odometry()
        # stop half a tick early: the mean stopping error is then about zero
        early_m = 0.5 * p.linear_mps * self.period_s
        deadline_s = self.clock.monotonic() + length_m / p.linear_mps * 3.0 + 2.0
        if ahead:
            self._drive_started()
        while True:
            odom = self._odometry()
            travelled_m = distance_m(start.x_m, start.y_m, odom.x_m, odom.y_m)
            if travelled_m >= length_m - early_m:
                return
            angular = self._drive_tick(odom, length_m - travelled_m) if ahead else None
            if self.clock.monotonic() > deadline_s:
                self._stall("drive" if ahead else "reverse", f"travelled {travelled_m:.2f} of {length_m:.2f} m")
            if angular is None:  # optional heading hold on the odometric yaw (the paper: none, gain 0)
                angular = p.heading_hold_gain * angle_diff(start.yaw_rad, odom.yaw_rad)
            angular = max(-p.angular_radps, min(p.angular_radps, angular))
            self._command("drive", p.linear_mps if ahead else -p.linear_mps, angular, odom)

    def _stall(self, what: str, detail: str) -> None:
        self._zero()
        raise SafetyStopError(f"{what} did not complete in time ({detail}); the base may be stuck")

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
