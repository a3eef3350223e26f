"""The simulated robot behind the wire-level fakes: a fake Husky A200 MCU and a fake Marvelmind
hedgehog on pseudo-terminals, so the *real* serial drivers run end to end against the world.

- The fake MCU's plant (:class:`SimWheelMotion`) hands the wheel speeds it is driving toward to
  the world as the body command ``v = (l + r) / 2``, ``ω = (r − l) / track`` and reports back the
  world's (noisy) wheel travel, so the encoders the driver reads follow the simulated robot —
  collisions included.
- The fake Marvelmind streams the fixes of a :class:`~drivers.sim.devices.SimBeacon` (noise,
  rate, mounting offset as configured), heading in degrees.

Run it in real time (``realtime_factor`` > 0): the drivers on the other end use the wall clock.
"""

from __future__ import annotations

from pathlib import Path

import structlog

from drivers.fake.a200_plant import WheelMotion, WheelTarget
from drivers.fake.husky_a200 import FakeA200
from drivers.sim.wire import STALE_TARGET_S, SimPlant, SimWireDevices
from drivers.sim.world import SimWorld

__all__ = ["STALE_TARGET_S", "SimSerialDevices", "SimWheelMotion"]

log = structlog.get_logger(__name__)


class SimWheelMotion(SimPlant):
    """A :data:`drivers.fake.a200_plant.MotionModel` backed by the simulated robot."""

    def __init__(self, world: SimWorld):
        self._last_travel = tuple(world.robot.wheel_travel_m)
        super().__init__(world)

    def __call__(self, target: WheelTarget, dt_s: float) -> WheelMotion:
        self._drive_sides(target.left_mps, target.right_mps)
        left, right = self.world.robot.wheel_travel_m
        delta = (left - self._last_travel[0], right - self._last_travel[1])
        self._last_travel = (left, right)
        return WheelMotion(delta[0], delta[1], *self._wheel_speeds())


class SimSerialDevices(SimWireDevices):
    """Both fakes, driven by ``world``. ``link_dir`` gets stable ``husky`` and ``marvelmind``
    symlinks to the pty slaves (like the udev names on the robot)."""

    def __init__(self, world: SimWorld, *, link_dir: str | Path | None = None, beacon_address: int = 5,
                 beacon_noise_m: float = 0.02, beacon_rate_hz: float = 16.0, heading_noise_deg: float = 1.0,
                 beacon_mount_offset_m: tuple[float, float] = (0.0, 0.0),
                 map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0):
        super().__init__(world, kind="serial", link_dir=link_dir, beacon_address=beacon_address,
                         beacon_noise_m=beacon_noise_m, beacon_rate_hz=beacon_rate_hz,
                         heading_noise_deg=heading_noise_deg, beacon_mount_offset_m=beacon_mount_offset_m,
                         map_from_beacon=map_from_beacon)
        self.motion = SimWheelMotion(world)
        self.mcu = FakeA200(link_path=self._link_path("husky"), clock=world.clock, motion=self.motion, seed=seed)
        self._start_marvelmind(address=beacon_address, rate_hz=beacon_rate_hz, seed=seed)
        log.info("sim.ptys_ready", husky=self.mcu.path, marvelmind=self.marvelmind.path)

    @property
    def husky_path(self) -> str:
        return self.mcu.path

    def _close_base(self) -> None:
        self.mcu.close()
        self.motion.close()
