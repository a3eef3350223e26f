"""Planar geometry, once for the whole tree: the stamped pose, angle arithmetic and the
unicycle arc step. Pure functions, no I/O; ``drivers/`` and ``huskyloc/`` both use it.

Conventions (DESIGN.md §4): lengths in metres, angles in radians counter-clockwise from +x,
wrapped into (−π, π] — ``wrap_angle(-π)`` is ``+π``, so a half turn has one spelling.
``t_mono_s`` is ``time.monotonic()`` seconds at which the pose was true (a frame's exposure,
a fix's reception, an encoder reading); ``0.0`` where no time applies (a goal, a transform).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "Pose2D",
    "angle_diff",
    "beacon_from_map",
    "distance_m",
    "heading_to",
    "integrate_arc",
    "interpolate_angle",
    "interpolate_pose",
    "propagate",
    "relative_motion",
    "wrap_angle",
    "wrap_angles",
]

#: below this heading change (rad) a step is integrated as a straight line: the arc formula's
#: radius divides by it
_STRAIGHT_RAD = 1e-9


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (−π, π].

    ``math.remainder`` is exact (IEEE remainder: no rounding), so the result never depends on
    the CPU; it returns [−π, π], and −π is the one value moved to +π.
    """
    wrapped = math.remainder(angle_rad, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def wrap_angles(angles_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """:func:`wrap_angle` over an array (training targets, decoded network batches), into (−π, π].

    numpy has no IEEE remainder, so this is the floored modulo; it may differ from the scalar
    form in the last bit, never in the convention.
    """
    a = np.asarray(angles_rad, dtype=np.float64)
    wrapped = np.remainder(a + math.pi, 2.0 * math.pi) - math.pi
    # remainder maps +π to −π; the map frame convention keeps +π
    return np.where(wrapped == -math.pi, math.pi, wrapped)


def angle_diff(target_rad: float, current_rad: float) -> float:
    """The signed shortest rotation from ``current_rad`` to ``target_rad``, in (−π, π]."""
    return wrap_angle(target_rad - current_rad)


def interpolate_angle(a_rad: float, b_rad: float, fraction: float) -> float:
    """Interpolate on the circle, along the shorter arc from ``a`` to ``b`` (0: a, 1: b)."""
    return wrap_angle(a_rad + fraction * angle_diff(b_rad, a_rad))


def distance_m(x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> float:
    """Euclidean distance from (x0, y0) to (x1, y1)."""
    return math.hypot(x1_m - x0_m, y1_m - y0_m)


def heading_to(x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> float:
    """The heading from (x0, y0) towards (x1, y1), in (−π, π]."""
    return wrap_angle(math.atan2(y1_m - y0_m, x1_m - x0_m))


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose, true at ``t_mono_s``; the frame (map, odom, world) is the holder's."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    t_mono_s: float = 0.0

    def offset(self, forward_m: float, left_m: float) -> Pose2D:
        """The pose of a point mounted at (forward, left) in this pose's body frame."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return Pose2D(self.x_m + c * forward_m - s * left_m, self.y_m + s * forward_m + c * left_m,
                      self.yaw_rad, self.t_mono_s)

    def distance_to(self, other: Pose2D) -> float:
        """Planar distance between the two positions (yaw and time ignored)."""
        return math.hypot(self.x_m - other.x_m, self.y_m - other.y_m)

    def turn_to(self, other: Pose2D) -> float:
        """Absolute yaw difference to ``other``, radians in [0, π]."""
        return abs(angle_diff(other.yaw_rad, self.yaw_rad))


def interpolate_pose(a: Pose2D, b: Pose2D, fraction: float) -> Pose2D:
    """Linear in position and time, along the shorter arc in yaw (0: ``a``, 1: ``b``)."""
    return Pose2D(a.x_m + fraction * (b.x_m - a.x_m), a.y_m + fraction * (b.y_m - a.y_m),
                  interpolate_angle(a.yaw_rad, b.yaw_rad, fraction),
                  a.t_mono_s + fraction * (b.t_mono_s - a.t_mono_s))


def integrate_arc(pose: Pose2D, distance_m: float, dyaw_rad: float, t_mono_s: float | None = None) -> Pose2D:
    """``pose`` after a unicycle step of ``distance_m`` along the body's forward axis while
    turning ``dyaw_rad``: exact for a constant-curvature arc, so many small steps and one big
    step of the same arc give the same pose. ``t_mono_s`` stamps the result (``None``: keep).

    A step turning less than 1e-9 rad is a straight line along the heading at its midpoint:
    second order, and the arc formula's own limit (whose radius would divide by ~0).
    """
    yaw = pose.yaw_rad
    if abs(dyaw_rad) < _STRAIGHT_RAD:
        heading = yaw + dyaw_rad / 2.0
        dx, dy = distance_m * math.cos(heading), distance_m * math.sin(heading)
    else:
        radius_m = distance_m / dyaw_rad
        dx = radius_m * (math.sin(yaw + dyaw_rad) - math.sin(yaw))
        dy = -radius_m * (math.cos(yaw + dyaw_rad) - math.cos(yaw))
    return Pose2D(pose.x_m + dx, pose.y_m + dy, wrap_angle(yaw + dyaw_rad),
                  pose.t_mono_s if t_mono_s is None else t_mono_s)


def relative_motion(start: Pose2D, end: Pose2D) -> tuple[float, float, float]:
    """Motion from ``start`` to ``end`` (both in one frame, e.g. odom) expressed in ``start``'s
    body frame: (forward_m, left_m, dyaw_rad)."""
    dx, dy = end.x_m - start.x_m, end.y_m - start.y_m
    c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
    return c * dx + s * dy, -s * dx + c * dy, angle_diff(end.yaw_rad, start.yaw_rad)


def propagate(pose: Pose2D, motion: tuple[float, float, float], t_mono_s: float) -> Pose2D:
    """``pose`` (e.g. map frame) moved by a body-frame ``motion`` from :func:`relative_motion`,
    stamped ``t_mono_s``."""
    forward_m, left_m, dyaw_rad = motion
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return Pose2D(pose.x_m + c * forward_m - s * left_m, pose.y_m + s * forward_m + c * left_m,
                  wrap_angle(pose.yaw_rad + dyaw_rad), t_mono_s)


def beacon_from_map(x_m: float, y_m: float, yaw_rad: float, *,
                    mount_offset_m: tuple[float, float] = (0.0, 0.0),
                    map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    heading_offset_rad: float = 0.0) -> tuple[float, float, float]:
    """The (x, y, heading) a hedgehog mounted at ``mount_offset_m`` (forward, left of the base
    centre) reports for a base pose in the map frame: the inverse of what a pose source does
    with ``pose.beacon_offset_m``, ``pose.map_from_beacon`` and ``pose.heading_offset_deg``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ox, oy = mount_offset_m
    dx, dy = x_m + c * ox - s * oy - map_from_beacon[0], y_m + s * ox + c * oy - map_from_beacon[1]
    ct, st = math.cos(map_from_beacon[2]), math.sin(map_from_beacon[2])
    return ct * dx + st * dy, -st * dx + ct * dy, wrap_angle(yaw_rad - map_from_beacon[2] - heading_offset_rad)
