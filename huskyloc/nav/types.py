"""Value types and interfaces shared by the navigator, its pose sources and its listeners."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

from drivers.types import Odometry
from huskyloc.nav.geometry import Pose2D

__all__ = ["NavListener", "Phase", "PoseEstimate", "PoseSource", "StepChecker", "TickSample", "Waypoint"]

Phase = Literal["settle", "rotate", "drive", "wait_pose"]


@dataclass(frozen=True, slots=True)
class Waypoint:
    x_m: float
    y_m: float
    name: str = ""


@dataclass(frozen=True, slots=True)
class PoseEstimate:
    """A pose from a pose source, in the map frame; ``t_mono_s`` is when it was true."""

    x_m: float
    y_m: float
    yaw_rad: float
    t_mono_s: float
    source: str
    inference_s: float = 0.0
    #: False when a filtering source rejected the measurement and kept its prediction
    measurement_accepted: bool = True

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x_m, self.y_m, self.yaw_rad, self.t_mono_s)


class PoseSource(Protocol):
    """Where Algorithm 1's "estimate pose" comes from."""

    name: str

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        """A pose measured at or after ``not_before_s`` (when the robot came to rest) where the
        source can tell, or ``None`` when none is available now (the navigator retries)."""
        ...


class StepChecker(Protocol):
    """The map check of a straight step (DESIGN.md §8.4)."""

    def segment_free(self, x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> bool:
        """True when the corridor from (x0, y0) to (x1, y1) is free of occupied/unknown cells."""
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
