"""Wheel odometry from Horizon encoder readings (spec §6.4), without I/O.

Encoder travel is a cumulative i32 in millimetres that wraps. Each reading's step is taken
modulo 2^32, so a rollover is seamless. A step larger than is physically plausible on either
side — ``jump_guard_m`` plus twice ``max_speed_mps`` times the time since the previous reading
(capped at 1 s, so a short dropout of the link does not lose real motion) — is a glitch, or an
MCU that restarted and counts from zero again: it is not integrated, and the reading becomes
the new reference, as husky_base adds such a jump to its offset. The first
reading is the origin. Thread-safe: the reader thread updates, any thread reads.
"""

from __future__ import annotations

import threading

import structlog

from drivers.geometry import Pose2D
from drivers.husky.horizon_messages import Encoders
from drivers.husky.kinematics import integrate_odometry, wheels_to_body
from drivers.types import Odometry

__all__ = ["EncoderOdometry", "travel_step_mm"]

log = structlog.get_logger(__name__)

_I32 = 1 << 32


def travel_step_mm(previous_mm: int, current_mm: int) -> int:
    """``current - previous`` for two i32 readings, taken across a wrap-around."""
    return (current_mm - previous_mm + (1 << 31)) % _I32 - (1 << 31)


class EncoderOdometry:
    """Integrates left/right encoder travel (indices 0 and 1) into a pose."""

    def __init__(self, track_width_m: float, skid_multiplier: float = 1.0, *, jump_guard_m: float = 0.165,
                 max_speed_mps: float = 1.0):
        self.track_width_m = track_width_m
        self.skid_multiplier = skid_multiplier
        self.jump_guard_m = jump_guard_m
        self.max_speed_mps = max_speed_mps
        self._lock = threading.Lock()
        self._pose = Pose2D()
        self._last_mm: tuple[int, int] | None = None
        self._t_s = float("-inf")
        self._linear_mps = 0.0
        self._angular_radps = 0.0
        self.readings = 0
        self.jumps = 0
        self.travelled_m = [0.0, 0.0]

    def update(self, encoders: Encoders, t_s: float) -> None:
        """Take one reading received at ``t_s``; readings with fewer than 2 encoders are ignored."""
        if len(encoders.travel_mm) < 2:
            return
        current = (encoders.travel_mm[0], encoders.travel_mm[1])
        speeds = encoders.speed_mps
        with self._lock:
            self.readings += 1
            dt_s, self._t_s = t_s - self._t_s, t_s
            self._linear_mps, self._angular_radps = wheels_to_body(
                speeds[0], speeds[1], self.track_width_m, self.skid_multiplier)
            previous, self._last_mm = self._last_mm, current
            if previous is None:
                return
            left_mm = travel_step_mm(previous[0], current[0])
            right_mm = travel_step_mm(previous[1], current[1])
            guard_mm = 1000.0 * (self.jump_guard_m + 2.0 * self.max_speed_mps * min(max(dt_s, 0.0), 1.0))
            if max(abs(left_mm), abs(right_mm)) > guard_mm:
                self.jumps += 1
                log.warning("a200.encoder_jump", left_mm=left_mm, right_mm=right_mm, guard_mm=round(guard_mm))
                return
            self.travelled_m[0] += left_mm / 1000.0
            self.travelled_m[1] += right_mm / 1000.0
            self._pose = integrate_odometry(self._pose, left_mm / 1000.0, right_mm / 1000.0,
                                            self.track_width_m, self.skid_multiplier)

    def odometry(self) -> Odometry:
        with self._lock:
            pose = self._pose
            return Odometry(pose.x_m, pose.y_m, pose.yaw_rad, t_mono_s=self._t_s,
                            linear_mps=self._linear_mps, angular_radps=self._angular_radps)
