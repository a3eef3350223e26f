"""Value types and interfaces shared by the navigator, its pose sources and its listeners."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

from drivers.geometry import Pose2D
from drivers.types import Odometry

__all__ = [
    "NavListener",
    "Phase",
    "PoseEstimate",
    "PoseSource",
    "RecoveringPoseSource",
    "StepChecker",
    "TickSample",
    "TrackingPoseSource",
    "TurnChecker",
    "Waypoint",
]

Phase = Literal["settle", "rotate", "drive", "wait_pose"]


@dataclass(frozen=True, slots=True)
class Waypoint:
    x_m: float
    y_m: float
    name: str = ""


@dataclass(frozen=True, slots=True)
class PoseEstimate:
    """The one stamped estimate every pose source hands Algorithm 1: a map-frame
    :class:`~drivers.geometry.Pose2D` (``pose.t_mono_s`` is when it was true: the frame's or
    the fix's time, never when it was computed) and how it came about."""

    pose: Pose2D
    #: which pose source made it (``localiser``, ``beacon``, ``fused``)
    source: str
    #: compute time from frame to pose (preprocessing + network); 0 where nothing is inferred
    inference_s: float = 0.0
    #: False when a filtering source rejected the measurement and kept its prediction
    measurement_accepted: bool = True

    @property
    def x_m(self) -> float:
        return self.pose.x_m

    @property
    def y_m(self) -> float:
        return self.pose.y_m

    @property
    def yaw_rad(self) -> float:
        return self.pose.yaw_rad

    @property
    def t_mono_s(self) -> float:
        return self.pose.t_mono_s


class PoseSource(Protocol):
    """Where Algorithm 1's "estimate pose" comes from."""

    name: str

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        """A pose measured at or after ``not_before_s`` (when the robot came to rest) where the
        source can tell, or ``None`` when none is available now (the navigator retries)."""
        ...


class TrackingPoseSource(Protocol):
    """A pose source that also estimates while the robot moves (``fused``: camera frames
    during a step, each aligned with the odometry at its frame's time)."""

    def track(self, odometry: Odometry) -> PoseEstimate | None:
        """Called every control tick while driving: a new estimate, valid at ``odometry``'s
        time, when a frame came in and was fused; else ``None`` (the belief moves on by
        odometry)."""
        ...


class RecoveringPoseSource(Protocol):
    """A pose source that can tell it is lost and start again from a consensus of views."""

    def lost_reason(self) -> str | None:
        """Why the source's estimates can no longer be trusted, or ``None``."""
        ...

    def observe(self, not_before_s: float) -> PoseEstimate | None:
        """One raw measurement taken at rest (no filtering), for the consensus."""
        ...

    def reinitialise(self, estimate: PoseEstimate, odometry: Odometry | None) -> PoseEstimate:
        """Start again from ``estimate`` (valid at ``odometry``'s time)."""
        ...


class StepChecker(Protocol):
    """The map check of a straight step (DESIGN.md §8.4)."""

    def segment_free(self, x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> bool:
        """True when the corridor from (x0, y0) to (x1, y1) is free of occupied/unknown cells."""
        ...


class TurnChecker(Protocol):
    """The map checks of the base's rectangle (DESIGN.md §8.4; :class:`huskyloc.safety.TurnCheck`):
    a rotation in place, and the leading end of a straight move (its sides are the
    :class:`StepChecker`'s)."""

    def turn_free(self, x_m: float, y_m: float, yaw_rad: float, turn_rad: float) -> bool:
        """May the base at (x, y, yaw) turn in place by ``turn_rad`` (sign = direction)?"""
        ...

    def move_free(self, x_m: float, y_m: float, yaw_rad: float, distance_m: float) -> bool:
        """Is the body free at the end of a straight move of ``distance_m`` (negative: back)?"""
        ...


@dataclass(frozen=True, slots=True)
class TickSample:
    """One control tick, for listeners (route log, watchdog, status)."""

    t_mono_s: float
    phase: Phase
    visit: int
    odometry: Odometry | None
    linear_mps: float
    angular_radps: float
    #: the navigator's belief: the last estimate moved on by odometry since
    estimated: Pose2D | None


class NavListener:
    """Callbacks from the navigator; override what you need (all run on the control thread)."""

    def on_tick(self, sample: TickSample) -> None:
        """Every control tick (at ``control_hz``)."""

    def on_estimate(self, visit: int, estimate: PoseEstimate, distance_m: float) -> None:
        """Every accepted "estimate pose" step."""

    def on_waypoint(self, visit: int, waypoint: Waypoint, event: str, t_mono_s: float) -> None:
        """``event`` is ``start``, ``reached`` or ``given_up``."""
