"""The simulated robot: skid-steer (unicycle) kinematics with speed and acceleration limits,
noisy wheel odometry, and a footprint that stops dead on contact.

The motion is kinematic: the commanded body velocity is approached at the acceleration
limits, the pose is integrated along the arc, and a step whose footprint would touch a
blocking solid is not taken (speed drops to zero and :attr:`SimRobot.blocked` is set) — the
robot never enters an obstacle. Wheel travel is ``v ∓ ω·track/2`` per side; the odometry
integrates it with multiplicative noise per wheel, so it drifts like real encoders. Poses are
:class:`drivers.geometry.Pose2D` stamped with sim time, moved by its one arc step
(:func:`drivers.geometry.integrate_arc`) for the body and the odometry alike.

Blocked, the wheels stand still (the encoders report it), or with ``Kinematics.wheel_slip``
they keep turning at the commanded speed while the body stays put, as slipping wheels do.
Each push into an obstacle is a :class:`ContactEpisode` (logged as ``sim.contact``): from the
first blocked step until the command no longer pushes into it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import structlog

from drivers.geometry import Pose2D, integrate_arc
from drivers.husky.kinematics import body_to_wheels
from drivers.sim.geometry import CollisionChecker
from drivers.types import VelocityCommand

__all__ = ["ContactEpisode", "Kinematics", "SimRobot"]

log = structlog.get_logger(__name__)

#: pushes less than this apart are one contact episode
EPISODE_GAP_S = 0.25


@dataclass(frozen=True)
class Kinematics:
    max_linear_mps: float = 1.0
    max_angular_radps: float = 2.0
    max_linear_accel_mps2: float = 1.0
    max_angular_accel_radps2: float = 3.0
    track_width_m: float = 0.555 * 1.875  # effective skid-steer track (A200 default x multiplier)
    odometry_noise: float = 0.01  # 1-sigma relative error of each wheel's travel
    #: blocked: the wheels keep turning at the commanded speed (encoders see it), the body stays
    wheel_slip: bool = False


@dataclass(frozen=True, slots=True)
class ContactEpisode:
    """One push into an obstacle: from the first blocked step until the command stopped
    pushing (``duration_s``), with the largest commanded speeds during it."""

    t_start_s: float
    duration_s: float
    commanded_mps: float
    commanded_radps: float
    hits: tuple[str, ...]
    wheel_slip: bool


@dataclass
class _OpenEpisode:
    start_s: float
    hits: list[str]
    max_linear_mps: float = 0.0
    max_angular_radps: float = 0.0
    #: the first step that did not push (None while pushing)
    released_s: float | None = None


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
        self.odom = Pose2D(0.0, 0.0, 0.0, start.t_mono_s)
        self.wheel_travel_m = [0.0, 0.0]  # left, right (noisy, as the encoders report it)
        self.blocked = False
        self.last_hits: list[str] = []
        self.collisions = 0
        #: what the wheels (encoders) turn at: the body's speed, zero when blocked, or the
        #: commanded speed when blocked and slipping (``Kinematics.wheel_slip``)
        self.wheel_linear_mps = 0.0
        self.wheel_angular_radps = 0.0
        self.contact_episodes: list[ContactEpisode] = []
        self._episode: _OpenEpisode | None = None

    def teleport(self, pose: Pose2D) -> None:
        """Put the robot somewhere (tests, sampling); velocities drop to zero."""
        self.pose = pose
        self.linear_mps = self.angular_radps = 0.0
        self.wheel_linear_mps = self.wheel_angular_radps = 0.0
        self.blocked = False
        self._episode = None

    def step(self, dt_s: float, command: VelocityCommand) -> bool:
        """Advance ``dt_s``; returns True if this step ran into something (a new contact)."""
        kin = self.kin
        v_target = max(-kin.max_linear_mps, min(kin.max_linear_mps, command.linear_mps))
        w_target = max(-kin.max_angular_radps, min(kin.max_angular_radps, command.angular_radps))
        v = _approach(self.linear_mps, v_target, kin.max_linear_accel_mps2 * dt_s)
        w = _approach(self.angular_radps, w_target, kin.max_angular_accel_radps2 * dt_s)
        t_s = self.pose.t_mono_s + dt_s
        new_contact = pushing = False
        if v == 0.0 and w == 0.0:
            self.linear_mps = self.angular_radps = 0.0
            self.pose = replace(self.pose, t_mono_s=t_s)
            # slipping wheels spin down on their own; still wheels read zero
            wheels = self._slew_wheels(0.0, 0.0, dt_s) if kin.wheel_slip else (0.0, 0.0)
        else:
            candidate = integrate_arc(self.pose, v * dt_s, w * dt_s, t_s)
            hits = self.checker.hits(candidate.x_m, candidate.y_m, candidate.yaw_rad)
            if hits:
                new_contact = not self.blocked
                pushing = self.blocked = True
                self.last_hits = hits
                self.collisions += int(new_contact)
                self.linear_mps = self.angular_radps = 0.0
                self.pose = replace(self.pose, t_mono_s=t_s)
                # blocked wheels stand still; slipping ones follow the command (wheel_slip)
                wheels = self._slew_wheels(v_target, w_target, dt_s) if kin.wheel_slip else (0.0, 0.0)
            else:
                self.blocked = False
                self.linear_mps, self.angular_radps = v, w
                self.pose = candidate
                # sliding along an edge during a push: slipping wheels keep spinning
                sliding = kin.wheel_slip and self._episode is not None
                wheels = self._slew_wheels(v_target, w_target, dt_s) if sliding else (v, w)
        self.wheel_linear_mps, self.wheel_angular_radps = wheels
        if wheels == (0.0, 0.0):
            self.odom = replace(self.odom, t_mono_s=t_s)
        else:
            self._odometry(wheels[0] * dt_s, wheels[1] * dt_s, t_s)
        self._track_episode(pushing, t_s, dt_s, command)
        return new_contact

    def _slew_wheels(self, v_target: float, w_target: float, dt_s: float) -> tuple[float, float]:
        kin = self.kin
        return (_approach(self.wheel_linear_mps, v_target, kin.max_linear_accel_mps2 * dt_s),
                _approach(self.wheel_angular_radps, w_target, kin.max_angular_accel_radps2 * dt_s))

    def _track_episode(self, pushing: bool, t_s: float, dt_s: float, command: VelocityCommand) -> None:
        """A contact episode lasts from the first blocked step until the command no longer
        pushes into the obstacle: its end is the first step that did not push, once
        ``EPISODE_GAP_S`` have passed without another push (a footprint sliding along an edge
        is blocked and free by turns, step to step: that is one push)."""
        episode = self._episode
        if pushing:
            if episode is None:
                self._episode = episode = _OpenEpisode(t_s - dt_s, list(self.last_hits))
            episode.max_linear_mps = max(episode.max_linear_mps, abs(command.linear_mps))
            episode.max_angular_radps = max(episode.max_angular_radps, abs(command.angular_radps))
            episode.released_s = None
            return
        if episode is None:
            return
        if episode.released_s is None:
            episode.released_s = t_s - dt_s
        if t_s - episode.released_s < EPISODE_GAP_S:
            return
        self._episode = None
        done = ContactEpisode(t_start_s=episode.start_s, duration_s=episode.released_s - episode.start_s,
                              commanded_mps=episode.max_linear_mps, commanded_radps=episode.max_angular_radps,
                              hits=tuple(episode.hits), wheel_slip=self.kin.wheel_slip)
        self.contact_episodes.append(done)
        log.info("sim.contact", t_s=round(done.t_start_s, 3), duration_s=round(done.duration_s, 3),
                 commanded_mps=round(done.commanded_mps, 3), commanded_radps=round(done.commanded_radps, 3),
                 hits=list(done.hits), wheel_slip=done.wheel_slip)

    @property
    def open_episode_s(self) -> float | None:
        """Start of the contact episode still going on, if any."""
        return None if self._episode is None else self._episode.start_s

    def _odometry(self, ds_m: float, dtheta_rad: float, t_s: float) -> None:
        # the skid-steer split is linear, so it splits a step's travel as it splits speeds
        sides = body_to_wheels(ds_m, dtheta_rad, self.kin.track_width_m)
        left, right = sides.left_mps, sides.right_mps
        if self.kin.odometry_noise > 0:
            noise = self.rng.normal(0.0, self.kin.odometry_noise, 2)
            left *= 1.0 + float(noise[0])
            right *= 1.0 + float(noise[1])
        self.wheel_travel_m[0] += left
        self.wheel_travel_m[1] += right
        self.odom = integrate_arc(self.odom, (left + right) / 2, (right - left) / self.kin.track_width_m, t_s)
