"""Autonomous traversal for random-walk capture, on an occupancy map inflated by the robot's
footprint plus a margin (so the robot's *centre* staying in free cells keeps its whole
footprint out of occupied and unknown cells).

- :class:`~huskyloc.safety.MapGuard` (in :mod:`huskyloc.safety.corridor`, shared with nav):
  the hard rule (DESIGN.md §8.4) applied to every command of every mode; the walker asks it
  for free runs and the stopping distance.
- :class:`RandomWalker`: drive straight for a random leg, turn in place by a random angle
  towards a heading with a free run, back off after a collision (reported by the base, or a
  contact found by :class:`huskyloc.safety.ContactDetector` from the wheels and the beacon's
  net displacement; the daemon passes both in). ``max_collisions`` collisions without the
  robot getting ``collision_reset_m`` away from them (net displacement from each, not a noisy
  path length) latch. ``walk: coverage`` makes the heading choice seek the (x, y, yaw) cells
  with the fewest samples instead.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import structlog

from drivers.geometry import Pose2D, angle_diff, wrap_angle
from drivers.types import ZERO_COMMAND, VelocityCommand
from huskyloc.capture.coverage import CoverageGrid
from huskyloc.config import CaptureConfig
from huskyloc.safety.corridor import MapGuard

__all__ = ["RandomWalker", "WalkParams", "WalkState"]

log = structlog.get_logger(__name__)

TURN_TOLERANCE_RAD = math.radians(2.0)
TURN_GAIN = 2.0
MIN_TURN_RATE_RADPS = 0.2
HEADING_HOLD_GAIN = 1.5
ESCAPE_PROBE_M = 0.3
HEADINGS = 36


@dataclass(frozen=True)
class WalkParams:
    """What the walker needs from the config (see ``CaptureConfig``)."""

    linear_mps: float = 0.4
    angular_radps: float = 0.8
    lookahead_m: float = 0.3
    accel_mps2: float = 1.0
    reaction_s: float = 0.25
    leg_min_m: float = 0.5
    leg_max_m: float = 3.0
    turn_min_rad: float = math.radians(20.0)
    turn_max_rad: float = math.pi
    backoff_m: float = 0.3
    max_collisions: int = 3
    collision_reset_m: float = 2.0
    coverage_seeking: bool = False

    @classmethod
    def from_config(cls, capture: CaptureConfig, cmd_timeout_s: float) -> WalkParams:
        return cls(linear_mps=capture.linear_mps, angular_radps=capture.angular_radps,
                   lookahead_m=capture.lookahead_m, accel_mps2=capture.accel_mps2,
                   reaction_s=cmd_timeout_s, leg_min_m=capture.leg_min_m, leg_max_m=capture.leg_max_m,
                   turn_min_rad=math.radians(capture.turn_min_deg),
                   turn_max_rad=math.radians(capture.turn_max_deg), backoff_m=capture.backoff_m,
                   max_collisions=capture.max_collisions, collision_reset_m=capture.collision_reset_m,
                   coverage_seeking=capture.walk == "coverage")


class WalkState(StrEnum):
    STRAIGHT = "straight"
    TURN = "turn"
    BACKOFF = "backoff"
    ESCAPE = "escape"
    STUCK = "stuck"
    LATCHED = "latched"


class RandomWalker:
    """The random (or coverage-seeking) walk as a state machine: ``step(pose, now_s,
    collision) -> VelocityCommand`` once per control cycle with the current map-frame pose."""

    def __init__(self, guard: MapGuard, params: WalkParams, rng: np.random.Generator,
                 coverage: CoverageGrid | None = None):
        if params.coverage_seeking and coverage is None:
            raise ValueError("the coverage-seeking walk needs a CoverageGrid")
        self.guard = guard
        self.params = params
        self.rng = rng
        self.coverage = coverage
        self.state = WalkState.TURN
        self.target_yaw_rad: float | None = None
        self.leg_m = 0.0
        self.leg_start: Pose2D | None = None
        self.collisions = 0
        #: where the recent collisions happened (map frame); one is forgotten once the robot
        #: has been ``collision_reset_m`` away from it
        self._collision_marks: deque[tuple[float, float]] = deque()
        self._min_turn_rad = params.turn_min_rad

    @property
    def collision_latched(self) -> bool:
        return self.state is WalkState.LATCHED

    def _clearance_needed_m(self) -> float:
        return self.guard.stopping_m(self.params.linear_mps) + self.params.lookahead_m

    # -- the state machine ------------------------------------------------------------------
    def step(self, pose: Pose2D, now_s: float, collision: bool = False) -> VelocityCommand:
        if self.state is WalkState.LATCHED:
            return ZERO_COMMAND
        self._forget_far_collisions(pose)
        if collision:
            self._on_collision(pose)
            if self.collision_latched:
                return ZERO_COMMAND
        if self.state not in (WalkState.BACKOFF, WalkState.ESCAPE) and not self.guard.is_free(pose.x_m, pose.y_m):
            self._set_state(WalkState.ESCAPE)
            self.target_yaw_rad = self._escape_heading(pose)
        handler = {WalkState.STRAIGHT: self._straight, WalkState.TURN: self._turn,
                   WalkState.BACKOFF: self._backoff, WalkState.ESCAPE: self._escape,
                   WalkState.STUCK: self._stuck}[self.state]
        return handler(pose, now_s)

    def _set_state(self, state: WalkState) -> None:
        if state is not self.state:
            log.debug("walker.state", state=str(state), previous=str(self.state))
            self.state = state

    def _straight(self, pose: Pose2D, now_s: float) -> VelocityCommand:
        assert self.leg_start is not None and self.target_yaw_rad is not None
        ahead_m = self.guard.free_run_m(pose, pose.yaw_rad, self._clearance_needed_m())
        if pose.distance_to(self.leg_start) >= self.leg_m or ahead_m < self._clearance_needed_m():
            return self._start_turn(pose, now_s)
        error = angle_diff(self.target_yaw_rad, pose.yaw_rad)
        limit = 0.3 * self.params.angular_radps
        return VelocityCommand(self.params.linear_mps, max(-limit, min(limit, HEADING_HOLD_GAIN * error)))

    def _turn(self, pose: Pose2D, now_s: float) -> VelocityCommand:
        if self.target_yaw_rad is None:
            return self._start_turn(pose, now_s)
        error = angle_diff(self.target_yaw_rad, pose.yaw_rad)
        if abs(error) <= TURN_TOLERANCE_RAD:
            self.leg_start = pose
            self.target_yaw_rad = pose.yaw_rad
            self._set_state(WalkState.STRAIGHT)
            return self._straight(pose, now_s)
        rate = max(MIN_TURN_RATE_RADPS, min(self.params.angular_radps, TURN_GAIN * abs(error)))
        return VelocityCommand(0.0, math.copysign(rate, error))

    def _backoff(self, pose: Pose2D, now_s: float) -> VelocityCommand:
        assert self.leg_start is not None
        speed = -0.5 * self.params.linear_mps
        if pose.distance_to(self.leg_start) >= self.params.backoff_m or not self.guard.allows(pose, speed):
            # turn away from it (as far as turn_max allows)
            self._min_turn_rad = max(self.params.turn_min_rad, min(math.pi / 2, self.params.turn_max_rad))
            return self._start_turn(pose, now_s)
        return VelocityCommand(speed, 0.0)

    def _escape(self, pose: Pose2D, now_s: float) -> VelocityCommand:
        if self.guard.is_free(pose.x_m, pose.y_m):
            return self._start_turn(pose, now_s)
        if self.target_yaw_rad is None:
            self.target_yaw_rad = self._escape_heading(pose)
        error = angle_diff(self.target_yaw_rad, pose.yaw_rad)
        if abs(error) > 4 * TURN_TOLERANCE_RAD:
            rate = max(MIN_TURN_RATE_RADPS, min(self.params.angular_radps, TURN_GAIN * abs(error)))
            return VelocityCommand(0.0, math.copysign(rate, error))
        speed = 0.5 * self.params.linear_mps
        if not self.guard.allows(pose, speed):
            self.target_yaw_rad = self._escape_heading(pose)
            return ZERO_COMMAND
        return VelocityCommand(speed, 0.0)

    def _stuck(self, pose: Pose2D, now_s: float) -> VelocityCommand:
        return self._start_turn(pose, now_s)

    def _start_turn(self, pose: Pose2D, now_s: float) -> VelocityCommand:
        choice = self._choose_heading(pose)
        self._min_turn_rad = self.params.turn_min_rad
        if choice is None:
            if self.state is not WalkState.STUCK:
                log.warning("walker.stuck", x_m=round(pose.x_m, 2), y_m=round(pose.y_m, 2))
            self._set_state(WalkState.STUCK)
            return ZERO_COMMAND
        self.target_yaw_rad, self.leg_m = choice
        self._set_state(WalkState.TURN)
        return self._turn(pose, now_s)

    # -- collisions -----------------------------------------------------------------------------
    def _forget_far_collisions(self, pose: Pose2D) -> None:
        reset_m = self.params.collision_reset_m
        self._collision_marks = deque(m for m in self._collision_marks
                                      if math.hypot(pose.x_m - m[0], pose.y_m - m[1]) <= reset_m)

    def _on_collision(self, pose: Pose2D) -> None:
        self.collisions += 1
        marks = self._collision_marks
        marks.append((pose.x_m, pose.y_m))
        if len(marks) >= self.params.max_collisions:
            log.error("walker.collision_latched", collisions=len(marks),
                      within_m=self.params.collision_reset_m)
            self._set_state(WalkState.LATCHED)
            return
        log.warning("walker.collision", count=self.collisions, x_m=round(pose.x_m, 2), y_m=round(pose.y_m, 2))
        self.leg_start = pose
        self._set_state(WalkState.BACKOFF)

    # -- heading choice ---------------------------------------------------------------------------
    def _choose_heading(self, pose: Pose2D) -> tuple[float, float] | None:
        """(heading, leg length) for the next leg, or None when no heading has a free run."""
        clearance = self._clearance_needed_m()
        reach = self.params.leg_max_m + clearance
        if self.params.coverage_seeking:
            return self._coverage_heading(pose, clearance, reach)
        need = clearance + self.params.leg_min_m
        for _ in range(24):
            magnitude = self.rng.uniform(self._min_turn_rad, self.params.turn_max_rad)
            heading = wrap_angle(pose.yaw_rad + (magnitude if self.rng.random() < 0.5 else -magnitude))
            run = self.guard.free_run_m(pose, heading, reach)
            if run >= need:
                leg = min(float(self.rng.uniform(self.params.leg_min_m, self.params.leg_max_m)), run - clearance)
                return heading, leg
        headings = pose.yaw_rad + np.linspace(-math.pi, math.pi, HEADINGS, endpoint=False)
        runs = [self.guard.free_run_m(pose, float(h), reach) for h in headings]
        best = int(np.argmax(runs))
        if runs[best] < clearance + self.guard.step_m:
            return None
        return wrap_angle(float(headings[best])), runs[best] - clearance

    def _coverage_heading(self, pose: Pose2D, clearance: float, reach: float) -> tuple[float, float] | None:
        assert self.coverage is not None
        best: tuple[float, float, float] | None = None
        offsets = np.linspace(-math.pi, math.pi, HEADINGS, endpoint=False) + self.rng.uniform(0, 2 * math.pi / HEADINGS)
        for offset in offsets:
            heading = wrap_angle(pose.yaw_rad + float(offset))
            run = self.guard.free_run_m(pose, heading, reach)
            leg = run - clearance
            if leg < min(self.params.leg_min_m, 0.2):
                continue
            along = np.arange(0.0, leg, 0.5 * self.coverage.cell_m)
            xs = pose.x_m + along * math.cos(heading)
            ys = pose.y_m + along * math.sin(heading)
            # the leg that passes through the most sample-free cells (in the yaw bin it will be
            # driven in) wins; mean count breaks near-ties, the random term breaks exact ones
            counts = self.coverage.counts_along(xs, ys, heading)
            score = -float(np.count_nonzero(counts == 0)) + 0.2 * float(counts.mean())
            score += 0.1 * float(self.rng.random())
            if best is None or score < best[0]:
                best = (score, heading, leg)
        if best is None:
            return None
        return best[1], best[2]

    def _escape_heading(self, pose: Pose2D) -> float:
        """The heading whose probe point has the most clearance from real obstacles."""
        headings = np.linspace(-math.pi, math.pi, HEADINGS, endpoint=False)
        scores = [self.guard.occupancy.clearance_m(pose.x_m + ESCAPE_PROBE_M * math.cos(h),
                                                   pose.y_m + ESCAPE_PROBE_M * math.sin(h)) for h in headings]
        return wrap_angle(float(headings[int(np.argmax(scores))]))
