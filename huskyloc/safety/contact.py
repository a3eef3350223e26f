"""Contact and stall detection from what a real robot has (DESIGN.md §8.6).

Nothing here needs the simulator: the evidence is what every backend reports.

- **Wheels** (``wheel``): the command the wire carries against the measured wheel speed
  (:attr:`Odometry.linear_mps` / ``angular_radps``: A200 encoder speeds of ``0x8800``, A300
  Lynx velocity feedback). Once a command has held long enough for the wheels to reach it
  (``settle_s``), measured speed below ``wheel_ratio`` of the command for ``wheel_window_s`` is
  a contact: blocked wheels.
- **Position** (``position``): the beacon's *net* displacement over ``position_window_s``
  (each end averaged over ``position_average_s`` of fixes, so 2 cm of noise does not add up
  the way a path length does) against the net displacement the odometry reports over the same
  interval (the command's, where there is no fresh odometry). Less than ``position_ratio`` of
  an expected ``min_expected_m`` or more is a contact: wheels that turn (slip) while the body
  does not move.
- **Motor current** (``current``, optional): a current at or above ``motor_current_a`` for
  ``wheel_window_s`` while commanded to move (the A200 reports it; never required).

:meth:`ContactDetector.update` is fed once per control cycle and returns a
:class:`ContactEvent` on the cycle the evidence becomes conclusive; the detector then starts
afresh (the reaction — back off, stop, latch — belongs to the caller). ``lookback_s`` says how
far before that event the contact may have begun, so samples taken since can be discarded.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import structlog

from drivers.types import Odometry, VelocityCommand
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.config import ContactConfig

__all__ = ["ContactDetector", "ContactEvent", "ContactParams", "PositionSample", "beacon_position"]

log = structlog.get_logger(__name__)

#: evidence older than this is not used (a disconnected base's odometry keeps its old time)
MAX_EVIDENCE_AGE_S = 0.5


@dataclass(frozen=True)
class ContactParams:
    """Thresholds (see ``contact:`` in the config and docs/husky-base.md for how they were chosen)."""

    wheel_window_s: float = 0.3
    wheel_ratio: float = 0.3
    settle_s: float = 0.5
    min_linear_mps: float = 0.1
    min_angular_radps: float = 0.3
    position_window_s: float = 0.8
    position_average_s: float = 0.2
    position_ratio: float = 0.5
    min_expected_m: float = 0.2
    motor_current_a: float | None = None

    def __post_init__(self) -> None:
        for name in ("wheel_window_s", "settle_s", "position_window_s", "position_average_s",
                     "min_linear_mps", "min_angular_radps", "min_expected_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("wheel_ratio", "position_ratio"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)}")

    @classmethod
    def from_config(cls, contact: ContactConfig) -> ContactParams:
        return cls(**{f.name: getattr(contact, f.name) for f in dataclasses.fields(cls)})

    @property
    def lookback_s(self) -> float:
        """How long before a detection the contact may have started (evidence windows plus
        the settle time and the averaging at the far end of the position window)."""
        return max(self.settle_s + self.wheel_window_s, self.position_window_s + self.position_average_s) \
            + MAX_EVIDENCE_AGE_S


@dataclass(frozen=True, slots=True)
class PositionSample:
    """A beacon-derived position (map or beacon frame: only differences are used)."""

    x_m: float
    y_m: float
    t_mono_s: float


@dataclass(frozen=True)
class ContactEvent:
    """A detected contact: when, from which evidence, and the numbers that decided it."""

    t_s: float
    evidence: str
    detail: dict[str, float] = field(default_factory=dict)


class _Timer:
    """How long a condition has held without a break."""

    def __init__(self) -> None:
        self.since_s: float | None = None

    def update(self, holds: bool, now_s: float) -> float:
        if not holds:
            self.since_s = None
            return 0.0
        if self.since_s is None:
            self.since_s = now_s
        return now_s - self.since_s


class ContactDetector:
    """One detector per running daemon; not thread-safe (the control loop owns it)."""

    def __init__(self, params: ContactParams | None = None):
        self.params = params or ContactParams()
        self.contacts = 0
        self._positions: deque[PositionSample] = deque()
        self._odometry: deque[Odometry] = deque()
        self._commands: deque[tuple[float, float]] = deque()  # (t_s, |linear|) for the command integral
        self._command_key: tuple[int, int] | None = None
        self._command_since_s = 0.0
        self._under_speed = _Timer()
        self._over_current = _Timer()
        self._reset_s = -math.inf

    @property
    def lookback_s(self) -> float:
        return self.params.lookback_s

    def reset(self, now_s: float) -> None:
        """Forget all evidence (after a contact, a stop, a latch): what follows starts afresh."""
        self._positions.clear()
        self._odometry.clear()
        self._commands.clear()
        self._command_key = None
        self._command_since_s = now_s
        self._under_speed = _Timer()
        self._over_current = _Timer()
        self._reset_s = now_s

    def update(self, now_s: float, command: VelocityCommand, odometry: Odometry | None,
               position: PositionSample | None = None,
               motor_currents_a: Sequence[float] | None = None) -> ContactEvent | None:
        """Feed one control cycle: the command on the wire now, the latest odometry and beacon
        position (either may be None or repeat the previous one). Returns the contact, if this
        cycle made it conclusive."""
        p = self.params
        odom = odometry if odometry is not None and now_s - odometry.t_mono_s <= MAX_EVIDENCE_AGE_S else None
        self._track_command(now_s, command)
        self._record(now_s, command, odom, position)
        moving = self._command_key is not None and self._command_key != (0, 0)
        settled = moving and now_s - self._command_since_s >= p.settle_s
        event = None
        if odom is not None:
            under = settled and self._under_speed_now(command, odom)
            held_s = self._under_speed.update(under, now_s)
            if held_s >= p.wheel_window_s:
                event = ContactEvent(now_s, "wheel", {
                    "commanded_mps": round(command.linear_mps, 3), "measured_mps": round(odom.linear_mps, 3),
                    "commanded_radps": round(command.angular_radps, 3),
                    "measured_radps": round(odom.angular_radps, 3), "held_s": round(held_s, 3)})
        else:
            self._under_speed.update(False, now_s)
        if event is None and moving:
            event = self._position_evidence(now_s)
        if event is None and p.motor_current_a is not None and motor_currents_a:
            high = settled and max(abs(a) for a in motor_currents_a) >= p.motor_current_a
            held_s = self._over_current.update(high, now_s)
            if held_s >= p.wheel_window_s:
                event = ContactEvent(now_s, "current", {"current_a": round(max(map(abs, motor_currents_a)), 2),
                                                        "held_s": round(held_s, 3)})
        if event is not None:
            self.contacts += 1
            log.warning("contact.detected", evidence=event.evidence, t_s=round(now_s, 3), **event.detail)
            self.reset(now_s)
        return event

    # -- evidence -----------------------------------------------------------------------------
    def _track_command(self, now_s: float, command: VelocityCommand) -> None:
        """The direction of the command; a new direction restarts the settle time."""
        p = self.params
        key = (_sign(command.linear_mps, p.min_linear_mps), _sign(command.angular_radps, p.min_angular_radps))
        if key != self._command_key:
            self._command_key = key
            self._command_since_s = now_s
            self._under_speed = _Timer()
            self._over_current = _Timer()

    def _under_speed_now(self, command: VelocityCommand, odom: Odometry) -> bool:
        p = self.params
        checks = ((command.linear_mps, odom.linear_mps, p.min_linear_mps),
                  (command.angular_radps, odom.angular_radps, p.min_angular_radps))
        # a component counts when it is commanded: its measured speed along the command
        return any(abs(cmd) >= floor and math.copysign(1.0, cmd) * measured < p.wheel_ratio * abs(cmd)
                   for cmd, measured, floor in checks)

    def _record(self, now_s: float, command: VelocityCommand, odom: Odometry | None,
                position: PositionSample | None) -> None:
        keep_s = self.params.position_window_s + 2 * self.params.position_average_s + MAX_EVIDENCE_AGE_S
        if position is not None and position.t_mono_s > self._reset_s and (
                not self._positions or position.t_mono_s > self._positions[-1].t_mono_s):
            self._positions.append(position)
        if odom is not None and (not self._odometry or odom.t_mono_s > self._odometry[-1].t_mono_s):
            self._odometry.append(odom)
        self._commands.append((now_s, abs(command.linear_mps)))
        for queue in (self._positions, self._odometry):
            while queue and queue[0].t_mono_s < now_s - keep_s:
                queue.popleft()
        while self._commands and self._commands[0][0] < now_s - keep_s:
            self._commands.popleft()

    def _position_evidence(self, now_s: float) -> ContactEvent | None:
        p = self.params
        positions = self._positions
        if len(positions) < 2 or now_s - positions[-1].t_mono_s > MAX_EVIDENCE_AGE_S:
            return None
        t_end = positions[-1].t_mono_s
        t_start = t_end - p.position_window_s
        if positions[0].t_mono_s > t_start - p.position_average_s / 2:
            return None  # not a whole window of fixes yet
        half = p.position_average_s / 2
        start = [s for s in positions if t_start - half <= s.t_mono_s <= t_start + half]
        end = [s for s in positions if s.t_mono_s >= t_end - p.position_average_s]
        if not start or not end:
            return None
        net_m = math.hypot(_mean(s.x_m for s in end) - _mean(s.x_m for s in start),
                           _mean(s.y_m for s in end) - _mean(s.y_m for s in start))
        # the ends' centre times: what odometry and command are compared over
        t0, t1 = _mean(s.t_mono_s for s in start), _mean(s.t_mono_s for s in end)
        expected_m, source = self._expected_m(t0, t1)
        if expected_m is None or expected_m < p.min_expected_m or net_m >= p.position_ratio * expected_m:
            return None
        return ContactEvent(now_s, "position", {"beacon_net_m": round(net_m, 3), "expected_m": round(expected_m, 3),
                                                "window_s": round(t1 - t0, 3), f"from_{source}": 1.0})

    def _expected_m(self, t0: float, t1: float) -> tuple[float | None, str]:
        odom = self._odometry
        if len(odom) >= 2 and odom[0].t_mono_s <= t0 and odom[-1].t_mono_s >= t1 - MAX_EVIDENCE_AGE_S:
            a, b = _odom_at(odom, t0), _odom_at(odom, t1)
            return math.hypot(b[0] - a[0], b[1] - a[1]), "odometry"
        commands = [(t, v) for t, v in self._commands if t0 <= t <= t1]
        if len(commands) < 2 or commands[0][0] - t0 > 0.2 or t1 - commands[-1][0] > 0.2:
            return None, "none"
        # the speed each cycle commanded, held until the next cycle
        total_m = sum(v * (tb - ta) for (ta, v), (tb, _) in itertools.pairwise(commands))
        return total_m, "command"


def beacon_position(poses: BeaconPoses) -> Callable[[], PositionSample | None]:
    """The position evidence of a beacon pose source: its newest valid map-frame position
    (the detector judges its age). Called once per control tick, it is also where the beacon
    poses are updated for that tick: the navigator's other readers (ground truth, the beacon
    pose source) only read them."""

    def latest() -> PositionSample | None:
        poses.update()
        pose = poses.latest()
        return None if pose is None else PositionSample(pose.x_m, pose.y_m, pose.t_mono_s)

    return latest


def _sign(value: float, floor: float) -> int:
    return 0 if abs(value) < floor else (1 if value > 0 else -1)


def _mean(values: Iterable[float]) -> float:
    items = list(values)
    return sum(items) / len(items)


def _odom_at(odom: deque[Odometry], t_s: float) -> tuple[float, float]:
    """Odometry position at ``t_s``, interpolated (held at the ends)."""
    previous = odom[0]
    if t_s <= previous.t_mono_s:
        return previous.x_m, previous.y_m
    for sample in odom:
        if sample.t_mono_s >= t_s:
            span = sample.t_mono_s - previous.t_mono_s
            f = 0.0 if span <= 0 else (t_s - previous.t_mono_s) / span
            return (previous.x_m + f * (sample.x_m - previous.x_m), previous.y_m + f * (sample.y_m - previous.y_m))
        previous = sample
    return previous.x_m, previous.y_m
