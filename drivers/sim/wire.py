"""What the wire-level fake rigs over the simulated world share (:mod:`drivers.sim.ptys` for the
A200 on a pseudo-terminal, :mod:`drivers.sim.can_devices` for the A300 on a python-can bus):

- :class:`SimPlant`: a fake base's plant that hands the body command it is driving toward to
  the world (and reads as zero once the fake stops calling it);
- :class:`SimWireDevices`: the sim beacon and the fake Marvelmind streaming its fixes, the
  real-time check, the ``link_dir`` folder, ``close()`` and the context manager. A rig opens
  its fake base between :meth:`SimWireDevices.__init__` and
  :meth:`SimWireDevices._start_marvelmind`, and closes it in :meth:`SimWireDevices._close_base`.
"""

from __future__ import annotations

import math
import threading
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Self

from drivers.fake.marvelmind import FakeMarvelmind
from drivers.husky.kinematics import body_to_wheels, wheels_to_body
from drivers.sim.devices import SimBeacon
from drivers.sim.world import SimWorld
from drivers.types import ZERO_COMMAND, VelocityCommand

__all__ = ["STALE_TARGET_S", "SimPlant", "SimWireDevices"]

#: a plant the fake stopped calling (thread gone) reads as zero after this much sim time
STALE_TARGET_S = 0.5


class SimPlant:
    """The world's command source for a fake base: the last body command the fake's plant
    step set, zero once it is older than :data:`STALE_TARGET_S` (sim time)."""

    def __init__(self, world: SimWorld):
        self.world = world
        self.track_m = world.options.kinematics.track_width_m
        self._lock = threading.Lock()
        self._command = ZERO_COMMAND
        self._command_t_s = float("-inf")
        world.attach_command_source(self.current_command)

    def current_command(self) -> VelocityCommand:
        with self._lock:
            if self.world.clock.monotonic() - self._command_t_s > STALE_TARGET_S:
                return ZERO_COMMAND
            return self._command

    def _set_command(self, command: VelocityCommand) -> None:
        """Hand ``command`` to the world (now, in sim time), then bring the world up to date."""
        with self._lock:
            self._command = command
            self._command_t_s = self.world.clock.monotonic()
        self.world.sync()

    def _drive_sides(self, left_mps: float, right_mps: float) -> None:
        """Hand the world the body command of the side speeds a fake base drives toward."""
        self._set_command(VelocityCommand(*wheels_to_body(left_mps, right_mps, self.track_m)))

    def _wheel_speeds(self) -> tuple[float, float]:
        """(left, right) m/s the robot's wheels turn at (zero when blocked, the command when
        slipping), which is what encoders see, not the body's speed."""
        robot = self.world.robot
        sides = body_to_wheels(robot.wheel_linear_mps, robot.wheel_angular_radps, self.track_m)
        return sides.left_mps, sides.right_mps

    def close(self) -> None:
        self.world.attach_command_source(None)


class SimWireDevices(ABC):
    """The sim beacon behind a fake Marvelmind (pty), driven by ``world``; a subclass adds the
    fake base. ``kind`` names the fakes in the real-time error."""

    def __init__(self, world: SimWorld, *, kind: str, link_dir: str | Path | None, beacon_address: int,
                 beacon_noise_m: float, beacon_rate_hz: float, heading_noise_deg: float,
                 beacon_mount_offset_m: tuple[float, float], map_from_beacon: tuple[float, float, float]):
        if world.clock.stepped:
            raise ValueError(f"the {kind} fakes need a real-time world (realtime_factor > 0)")
        self._links = Path(link_dir) if link_dir is not None else None
        if self._links is not None:
            self._links.mkdir(parents=True, exist_ok=True)
        self.world = world
        # the fake's own latency stands in for the radio; the sim beacon adds none
        self.beacon = SimBeacon(world, address=beacon_address, noise_m=beacon_noise_m, rate_hz=beacon_rate_hz,
                                latency_s=0.0, heading_noise_deg=heading_noise_deg,
                                mount_offset_m=beacon_mount_offset_m, map_from_beacon=map_from_beacon)

    def _link_path(self, name: str) -> Path | None:
        """``link_dir/name`` (a stable symlink to a pty slave), or None without ``link_dir``."""
        return None if self._links is None else self._links / name

    def _start_marvelmind(self, *, address: int, rate_hz: float, seed: int) -> None:
        self.marvelmind = FakeMarvelmind(self._pose, address=address, rate_hz=rate_hz,
                                         link_path=self._link_path("marvelmind"), clock=self.world.clock, seed=seed)
        self.marvelmind.start()

    def _pose(self) -> tuple[float, float, float, float | None] | None:
        fix = self.beacon.latest(max_age_s=1.0)
        if fix is None:
            return None
        heading = None if fix.heading_rad is None else math.degrees(fix.heading_rad)
        return fix.x_m, fix.y_m, fix.z_m, heading

    @property
    def marvelmind_path(self) -> str:
        return self.marvelmind.path

    @abstractmethod
    def _close_base(self) -> None:
        """Close the fake base and its plant."""

    def close(self) -> None:
        self.marvelmind.stop()
        self._close_base()
        self.beacon.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
