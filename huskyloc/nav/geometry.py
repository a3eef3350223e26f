"""Planar geometry for navigation: angles in radians, counter-clockwise from +x, wrapped into
(−π, π] (DESIGN.md §4). Pure functions, no I/O."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Pose2D", "angle_diff", "distance_m", "heading_to", "propagate", "relative_motion", "wrap_angle"]


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose; ``t_mono_s`` is when it was true (the frame's or the fix's time)."""

    x_m: float
    y_m: float
    yaw_rad: float
    t_mono_s: float = 0.0


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (−π, π]."""
    wrapped = math.remainder(angle_rad, math.tau)  # in [−π, π]
    return math.pi if wrapped == -math.pi else wrapped


def angle_diff(target_rad: float, current_rad: float) -> float:
    """The signed shortest rotation from ``current_rad`` to ``target_rad``, in (−π, π]."""
    return wrap_angle(target_rad - current_rad)


def distance_m(x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> float:
    return math.hypot(x1_m - x0_m, y1_m - y0_m)


def heading_to(x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> float:
    """The heading H from (x0, y0) towards (x1, y1), in (−π, π]."""
    return wrap_angle(math.atan2(y1_m - y0_m, x1_m - x0_m))


def relative_motion(start: Pose2D, end: Pose2D) -> tuple[float, float, float]:
    """Motion from ``start`` to ``end`` (both in one frame, e.g. odom) expressed in ``start``'s
    body frame: (forward_m, left_m, dyaw_rad)."""
    dx, dy = end.x_m - start.x_m, end.y_m - start.y_m
    c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
    return c * dx + s * dy, -s * dx + c * dy, angle_diff(end.yaw_rad, start.yaw_rad)


def propagate(pose: Pose2D, motion: tuple[float, float, float], t_mono_s: float) -> Pose2D:
    """``pose`` (map frame) moved by a body-frame ``motion`` from :func:`relative_motion`."""
    forward_m, left_m, dyaw_rad = motion
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return Pose2D(pose.x_m + c * forward_m - s * left_m, pose.y_m + s * forward_m + c * left_m,
                  wrap_angle(pose.yaw_rad + dyaw_rad), t_mono_s)
