"""The sample trigger (issue 5): a new sample when the robot moved more than
``trigger_distance_m`` or turned more than ``trigger_angle_deg`` since the last sample,
evaluated on every camera frame whose pose is known."""

from __future__ import annotations

import math

from drivers.geometry import Pose2D, angle_diff
from drivers.types import Odometry

__all__ = ["MotionTrigger"]


class MotionTrigger:
    """Distance-or-angle trigger. :meth:`check` asks, :meth:`mark` records a taken sample, so
    a sample that could not be stored (queue full) does not move the reference pose."""

    def __init__(self, distance_m: float, angle_deg: float):
        if distance_m <= 0 or angle_deg <= 0:
            raise ValueError("trigger thresholds must be > 0")
        self.distance_m = distance_m
        self.angle_rad = math.radians(angle_deg)
        self.last: Pose2D | None = None

    def check(self, pose: Pose2D) -> bool:
        if self.last is None:
            return True
        return pose.distance_to(self.last) > self.distance_m or pose.turn_to(self.last) > self.angle_rad

    def mark(self, pose: Pose2D) -> None:
        self.last = pose

    def wheels_still(self, since: Odometry | None, now: Odometry | None) -> bool:
        """The wheels moved and turned less than half the thresholds from ``since`` (the last
        sample) to ``now``: a trigger then is pose noise on a robot standing still (a teleop
        pause would fill the dataset with copies of one view). False without both readings."""
        if since is None or now is None:
            return False
        moved_m = math.hypot(now.x_m - since.x_m, now.y_m - since.y_m)
        turned_rad = abs(angle_diff(now.yaw_rad, since.yaw_rad))
        return moved_m < 0.5 * self.distance_m and turned_rad < 0.5 * self.angle_rad
