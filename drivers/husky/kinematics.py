"""Skid-steer kinematics for the Husky (A200 and A300), as pure functions.

Conventions (spec §6.3–§6.4, DOC-A200): forward is positive on both sides; yaw is
counter-clockwise; ``v = (vR + vL) / 2`` and ``w = (vR - vL) / W`` with the *effective* track
``W = track_width_m * skid_multiplier``. The multiplier is Clearpath's empirical skid-steer
correction (``wheel_separation_multiplier`` of diff_drive_controller); like that controller,
the same effective track is used for commands and for odometry, so a commanded turn rate and
the odometry's turn rate agree.

These functions are shared by both base drivers; keep their signatures stable. The pose type,
angle wrapping and the arc step itself are :mod:`drivers.geometry`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.geometry import Pose2D, integrate_arc

__all__ = [
    "WheelSpeeds",
    "body_to_wheels",
    "clamp_body",
    "effective_track_m",
    "integrate_odometry",
    "saturate_wheels",
    "slew_toward",
    "wheels_to_body",
]


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    """Ground speed of each side in m/s (forward positive)."""

    left_mps: float
    right_mps: float


def effective_track_m(track_width_m: float, skid_multiplier: float = 1.0) -> float:
    """The track used by the kinematics; raises ValueError unless both are > 0."""
    if track_width_m <= 0.0 or skid_multiplier <= 0.0:
        raise ValueError(f"track_width_m and skid_multiplier must be > 0, got {track_width_m}, {skid_multiplier}")
    return track_width_m * skid_multiplier


def body_to_wheels(linear_mps: float, angular_radps: float, track_width_m: float,
                   skid_multiplier: float = 1.0) -> WheelSpeeds:
    """Side speeds that realise a body velocity (no limits applied)."""
    half_w = effective_track_m(track_width_m, skid_multiplier) / 2.0
    return WheelSpeeds(linear_mps - angular_radps * half_w, linear_mps + angular_radps * half_w)


def wheels_to_body(left_mps: float, right_mps: float, track_width_m: float,
                   skid_multiplier: float = 1.0) -> tuple[float, float]:
    """``(linear_mps, angular_radps)`` of the body for the given side speeds."""
    track = effective_track_m(track_width_m, skid_multiplier)
    return (right_mps + left_mps) / 2.0, (right_mps - left_mps) / track


def saturate_wheels(speeds: WheelSpeeds, max_speed_mps: float) -> WheelSpeeds:
    """Scale both sides by the same factor so neither exceeds ``max_speed_mps``.

    Keeping the ratio keeps the path's curvature: a turn that is too fast becomes the same turn,
    slower, instead of a different turn (spec §6.3). Non-finite input yields zero.
    """
    if max_speed_mps < 0.0:
        raise ValueError(f"max_speed_mps must be >= 0, got {max_speed_mps}")
    left, right = speeds.left_mps, speeds.right_mps
    if not (math.isfinite(left) and math.isfinite(right)):
        return WheelSpeeds(0.0, 0.0)
    peak = max(abs(left), abs(right))
    if peak <= max_speed_mps:
        return speeds
    scale = max_speed_mps / peak
    return WheelSpeeds(left * scale, right * scale)


def clamp_body(linear_mps: float, angular_radps: float, max_linear_mps: float,
               max_angular_radps: float) -> tuple[float, float]:
    """Clamp each body component to its limit; non-finite components become zero."""
    def clamp(value: float, limit: float) -> float:
        if not math.isfinite(value):
            return 0.0
        return max(-limit, min(limit, value))

    return clamp(linear_mps, max_linear_mps), clamp(angular_radps, max_angular_radps)


def slew_toward(current: float, target: float, max_step: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_step`` (an acceleration limit)."""
    if max_step < 0.0:
        raise ValueError(f"max_step must be >= 0, got {max_step}")
    delta = target - current
    if abs(delta) <= max_step:
        return target
    return current + math.copysign(max_step, delta)


def integrate_odometry(pose: Pose2D, left_delta_m: float, right_delta_m: float, track_width_m: float,
                       skid_multiplier: float = 1.0) -> Pose2D:
    """The pose after each side travelled ``*_delta_m``: the body moved the sides' mean and
    turned their difference over the track, along the arc (:func:`drivers.geometry.integrate_arc`,
    exact for a constant curvature). The pose keeps its ``t_mono_s``: the caller stamps it.
    """
    track = effective_track_m(track_width_m, skid_multiplier)
    distance_m = (right_delta_m + left_delta_m) / 2.0
    dyaw_rad = (right_delta_m - left_delta_m) / track
    return integrate_arc(pose, distance_m, dyaw_rad)
