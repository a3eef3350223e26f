"""The simulated robot: skid-steer (unicycle) kinematics with speed and acceleration limits,
noisy wheel odometry, and a footprint that stops dead on contact.

The motion is kinematic: the commanded body velocity is approached at the acceleration
limits, the pose is integrated along the arc, and a step whose footprint would touch a
blocking solid is not taken (speed drops to zero and :attr:`SimRobot.blocked` is set) — the
robot never enters an obstacle. Wheel travel is ``v ∓ ω·track/2`` per side; the odometry
integrates it with multiplicative noise per wheel, so it drifts like real encoders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.sim.geometry import CollisionChecker
from drivers.types import VelocityCommand

__all__ = ["Kinematics", "Pose2D", "SimRobot", "wrap_angle"]


def wrap_angle(angle_rad: float) -> float:
    """Angle in (-π, π]."""
    wrapped = math.atan2(math.sin(angle_rad), math.cos(angle_rad))
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True, slots=True)
class Pose2D:
    x_m: float
    y_m: float
    yaw_rad: float
    t_s: float = 0.0


@dataclass(frozen=True)
class Kinematics:
    max_linear_mps: float = 1.0
    max_angular_radps: float = 2.0
    max_linear_accel_mps2: float = 1.0
    max_angular_accel_radps2: float = 3.0
    track_width_m: float = 0.555 * 1.875  # effective skid-steer track (A200 default x multiplier)
    odometry_noise: float = 0.01  # 1-sigma relative error of each wheel's travel


def _approach(current: float, target: float, max_step: float) -> float:
    return current + max(-max_step, min(max_step, target - current))


class SimRobot:
    """True pose, actual velocities, odometry and wheel totals of the simulated base."""

    def __init__(self, checker: CollisionChecker, start: Pose2D, kinematics: Kinematics,
                 rng: np.random.Generator):
        self.checker = checker
        self.kin = kinematics
        self.rng = rng
        self.pose = start
        self.linear_mps = 0.0
        self.angular_radps = 0.0
        self.odom = Pose2D(0.0, 0.0, 0.0, start.t_s)
        self.wheel_travel_m = [0.0, 0.0]  # left, right (noisy, as the encoders report it)
        self.blocked = False
        self.last_hits: list[str] = []
        self.collisions = 0

    def teleport(self, pose: Pose2D) -> None:
        """Put the robot somewhere (tests, sampling); velocities drop to zero."""
        self.pose = pose
        self.linear_mps = self.angular_radps = 0.0
        self.blocked = False

    def step(self, dt_s: float, command: VelocityCommand) -> bool:
        """Advance ``dt_s``; returns True if this step ran into something (a new contact)."""
        kin = self.kin
        v_target = max(-kin.max_linear_mps, min(kin.max_linear_mps, command.linear_mps))
        w_target = max(-kin.max_angular_radps, min(kin.max_angular_radps, command.angular_radps))
        v = _approach(self.linear_mps, v_target, kin.max_linear_accel_mps2 * dt_s)
        w = _approach(self.angular_radps, w_target, kin.max_angular_accel_radps2 * dt_s)
        t_s = self.pose.t_s + dt_s
        if v == 0.0 and w == 0.0:
            self.linear_mps = self.angular_radps = 0.0
            self.pose = Pose2D(self.pose.x_m, self.pose.y_m, self.pose.yaw_rad, t_s)
            self.odom = Pose2D(self.odom.x_m, self.odom.y_m, self.odom.yaw_rad, t_s)
            return False
        candidate = _integrate(self.pose, v * dt_s, w * dt_s, t_s)
        hits = self.checker.hits(candidate.x_m, candidate.y_m, candidate.yaw_rad)
        if hits:
            new_contact = not self.blocked
            self.blocked = True
            self.last_hits = hits
            self.collisions += int(new_contact)
            self.linear_mps = self.angular_radps = 0.0
            self.pose = Pose2D(self.pose.x_m, self.pose.y_m, self.pose.yaw_rad, t_s)
            self.odom = Pose2D(self.odom.x_m, self.odom.y_m, self.odom.yaw_rad, t_s)
            return new_contact
        self.blocked = False
        self.linear_mps, self.angular_radps = v, w
        self.pose = candidate
        self._odometry(v * dt_s, w * dt_s, t_s)
        return False

    def _odometry(self, ds_m: float, dtheta_rad: float, t_s: float) -> None:
        half_track = self.kin.track_width_m / 2
        left = ds_m - dtheta_rad * half_track
        right = ds_m + dtheta_rad * half_track
        if self.kin.odometry_noise > 0:
            noise = self.rng.normal(0.0, self.kin.odometry_noise, 2)
            left *= 1.0 + float(noise[0])
            right *= 1.0 + float(noise[1])
        self.wheel_travel_m[0] += left
        self.wheel_travel_m[1] += right
        self.odom = _integrate(self.odom, (left + right) / 2, (right - left) / self.kin.track_width_m, t_s)


def _integrate(pose: Pose2D, ds_m: float, dtheta_rad: float, t_s: float) -> Pose2D:
    """Exact arc integration of a unicycle step."""
    if abs(dtheta_rad) < 1e-9:
        dx, dy = ds_m * math.cos(pose.yaw_rad), ds_m * math.sin(pose.yaw_rad)
    else:
        radius = ds_m / dtheta_rad
        dx = radius * (math.sin(pose.yaw_rad + dtheta_rad) - math.sin(pose.yaw_rad))
        dy = -radius * (math.cos(pose.yaw_rad + dtheta_rad) - math.cos(pose.yaw_rad))
    return Pose2D(pose.x_m + dx, pose.y_m + dy, wrap_angle(pose.yaw_rad + dtheta_rad), t_s)
