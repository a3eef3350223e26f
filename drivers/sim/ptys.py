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

import math
import threading
from pathlib import Path

import structlog

from drivers.fake.husky_a200 import FakeA200, WheelMotion, WheelTarget
from drivers.fake.marvelmind import FakeMarvelmind
from drivers.sim.devices import SimBeacon
from drivers.sim.world import SimWorld
from drivers.types import ZERO_COMMAND, VelocityCommand

__all__ = ["SimSerialDevices", "SimWheelMotion"]

log = structlog.get_logger(__name__)

#: a plant the MCU stopped calling (thread gone) reads as zero after this much sim time
STALE_TARGET_S = 0.5


class SimWheelMotion:
    """A :data:`drivers.fake.husky_a200.MotionModel` backed by the simulated robot."""

    def __init__(self, world: SimWorld):
        self.world = world
        self.track_m = world.options.kinematics.track_width_m
        self._lock = threading.Lock()
        self._command = ZERO_COMMAND
        self._command_t_s = float("-inf")
        self._last_travel = tuple(world.robot.wheel_travel_m)
        world.attach_command_source(self.current_command)

    def current_command(self) -> VelocityCommand:
        with self._lock:
            if self.world.clock.monotonic() - self._command_t_s > STALE_TARGET_S:
                return ZERO_COMMAND
            return self._command

    def __call__(self, target: WheelTarget, dt_s: float) -> WheelMotion:
        command = VelocityCommand((target.left_mps + target.right_mps) / 2,
                                  (target.right_mps - target.left_mps) / self.track_m)
        with self._lock:
            self._command = command
            self._command_t_s = self.world.clock.monotonic()
        self.world.sync()
        robot = self.world.robot
        left, right = robot.wheel_travel_m
        delta = (left - self._last_travel[0], right - self._last_travel[1])
        self._last_travel = (left, right)
        # what the wheels turn at (zero when blocked, the command when slipping), not the body
        half = robot.wheel_angular_radps * self.track_m / 2
        return WheelMotion(delta[0], delta[1], robot.wheel_linear_mps - half, robot.wheel_linear_mps + half)

    def close(self) -> None:
        self.world.attach_command_source(None)


class SimSerialDevices:
    """Both fakes, driven by ``world``. ``link_dir`` gets stable ``husky`` and ``marvelmind``
    symlinks to the pty slaves (like the udev names on the robot)."""

    def __init__(self, world: SimWorld, *, link_dir: str | Path | None = None, beacon_address: int = 5,
                 beacon_noise_m: float = 0.02, beacon_rate_hz: float = 16.0, heading_noise_deg: float = 1.0,
                 beacon_mount_offset_m: tuple[float, float] = (0.0, 0.0),
                 map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0):
        if world.clock.stepped:
            raise ValueError("the serial fakes need a real-time world (realtime_factor > 0)")
        links = Path(link_dir) if link_dir is not None else None
        if links is not None:
            links.mkdir(parents=True, exist_ok=True)
        self.world = world
        # the fake's own latency stands in for the radio; the sim beacon adds none
        self.beacon = SimBeacon(world, address=beacon_address, noise_m=beacon_noise_m, rate_hz=beacon_rate_hz,
                                latency_s=0.0, heading_noise_deg=heading_noise_deg,
                                mount_offset_m=beacon_mount_offset_m, map_from_beacon=map_from_beacon)
        self.motion = SimWheelMotion(world)
        self.mcu = FakeA200(link_path=None if links is None else links / "husky", clock=world.clock,
                            motion=self.motion, seed=seed)
        self.marvelmind = FakeMarvelmind(self._pose, address=beacon_address, rate_hz=beacon_rate_hz,
                                         link_path=None if links is None else links / "marvelmind",
                                         clock=world.clock, seed=seed)
        self.marvelmind.start()
        log.info("sim.ptys_ready", husky=self.mcu.path, marvelmind=self.marvelmind.path)

    def _pose(self) -> tuple[float, float, float, float | None] | None:
        fix = self.beacon.latest(max_age_s=1.0)
        if fix is None:
            return None
        heading = None if fix.heading_rad is None else math.degrees(fix.heading_rad)
        return fix.x_m, fix.y_m, fix.z_m, heading

    @property
    def husky_path(self) -> str:
        return self.mcu.path

    @property
    def marvelmind_path(self) -> str:
        return self.marvelmind.path

    def close(self) -> None:
        self.marvelmind.stop()
        self.mcu.close()
        self.motion.close()
        self.beacon.close()

    def __enter__(self) -> SimSerialDevices:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
