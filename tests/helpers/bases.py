"""A kinematic Husky behind the real :class:`drivers.contracts.Base` (command timeout, e-stop
latch), stepped by a :class:`helpers.ScriptedClock`: for tests of what drives the base."""

from __future__ import annotations

import math

from drivers.contracts import Base
from drivers.geometry import wrap_angle
from drivers.types import BaseStatus, Odometry
from helpers.clocks import ScriptedClock

__all__ = ["UnicycleBase"]


class UnicycleBase(Base):
    """Integrates the command the contract says the wire carries; ``track`` is every position
    it passed, ``odom_frozen`` stops its odometry (a stuck encoder), ``collision`` its status bit."""

    def __init__(self, clock: ScriptedClock, x_m: float = 0.0, y_m: float = 0.0, yaw_rad: float = 0.0):
        super().__init__(cmd_timeout_s=0.25, clock=clock)
        self.x_m, self.y_m, self.yaw_rad = x_m, y_m, yaw_rad
        self.odom_frozen = False
        self.collision = False
        self._odom = Odometry(x_m, y_m, yaw_rad, clock.now_s)
        self.max_speed_seen = 0.0
        self.track: list[tuple[float, float]] = [(x_m, y_m)]
        #: (x, y, yaw) at every step, for footprint checks
        self.poses: list[tuple[float, float, float]] = [(x_m, y_m, yaw_rad)]
        clock.on_step.append(self._step)

    def _step(self, dt: float) -> None:
        cmd = self.current_command()
        self.max_speed_seen = max(self.max_speed_seen, abs(cmd.linear_mps))
        self.yaw_rad = wrap_angle(self.yaw_rad + cmd.angular_radps * dt)
        self.x_m += cmd.linear_mps * dt * math.cos(self.yaw_rad)
        self.y_m += cmd.linear_mps * dt * math.sin(self.yaw_rad)
        self.track.append((self.x_m, self.y_m))
        self.poses.append((self.x_m, self.y_m, self.yaw_rad))
        if not self.odom_frozen:
            self._odom = Odometry(self.x_m, self.y_m, self.yaw_rad, self.clock.monotonic())

    def odometry(self) -> Odometry:
        return self._odom

    def status(self) -> BaseStatus:
        return BaseStatus(connected=True, estop_latched=self.estop_latched, collision=self.collision)

    def _close(self) -> None:
        pass
