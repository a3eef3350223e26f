"""The simulated robot behind fake Lynx motor controllers (A300) on a python-can bus, plus the
fake Marvelmind on a pseudo-terminal: the A300 counterpart of :mod:`drivers.sim.ptys`.

- :class:`SimLynxMotion` is the fake controllers' plant (:class:`drivers.fake.lynx.LynxMotion`):
  each side's demand (mean of its wheels, joint direction taken out, times the wheel radius)
  becomes the world's body command ``v = (l + r) / 2``, ``ω = (r − l) / track``; the velocities
  it reports back are the simulated robot's *wheel* speeds, so a blocked robot reports blocked
  wheels, and with ``wheel_slip`` the commanded speed while the body stays put.
- python-can's ``virtual`` bus lives inside one process: the driver under test runs in the same
  process as the world (``socketcan``/``vcan0`` crosses processes).

Run it in real time (``realtime_factor`` > 0): the driver on the other end uses the wall clock.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from pathlib import Path

import structlog

from drivers.fake.lynx import FakeLynx
from drivers.fake.marvelmind import FakeMarvelmind
from drivers.husky.a300 import A300_JOINTS, LynxJoint
from drivers.sim.devices import SimBeacon
from drivers.sim.world import SimWorld
from drivers.types import ZERO_COMMAND, VelocityCommand

__all__ = ["SimCanDevices", "SimLynxMotion"]

log = structlog.get_logger(__name__)

#: a plant the fake stopped calling (thread gone) reads as zero after this much sim time
STALE_TARGET_S = 0.5


class SimLynxMotion:
    """A :class:`drivers.fake.lynx.LynxMotion` backed by the simulated robot."""

    def __init__(self, world: SimWorld, *, wheel_radius_m: float = 0.1625,
                 joints: tuple[LynxJoint, ...] = A300_JOINTS):
        self.world = world
        self.wheel_radius_m = wheel_radius_m
        self.joints = joints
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

    def step(self, demands_radps: Mapping[int, float], dt_s: float) -> Mapping[int, float]:
        sides: dict[str, list[float]] = {"left": [], "right": []}
        for joint in self.joints:
            if joint.node_id in demands_radps:
                sides[joint.side].append(demands_radps[joint.node_id] * joint.direction * self.wheel_radius_m)
        left = sum(sides["left"]) / len(sides["left"]) if sides["left"] else 0.0
        right = sum(sides["right"]) / len(sides["right"]) if sides["right"] else 0.0
        with self._lock:
            self._command = VelocityCommand((left + right) / 2, (right - left) / self.track_m)
            self._command_t_s = self.world.clock.monotonic()
        self.world.sync()
        robot = self.world.robot
        half = robot.wheel_angular_radps * self.track_m / 2
        speed = {"left": robot.wheel_linear_mps - half, "right": robot.wheel_linear_mps + half}
        return {j.node_id: speed[j.side] / self.wheel_radius_m * j.direction for j in self.joints}

    def close(self) -> None:
        self.world.attach_command_source(None)


class SimCanDevices:
    """Fake Lynx nodes on ``interface:channel`` and a fake Marvelmind (pty), driven by ``world``."""

    def __init__(self, world: SimWorld, channel: str, *, interface: str = "virtual",
                 link_dir: str | Path | None = None, beacon_address: int = 5, beacon_noise_m: float = 0.02,
                 beacon_rate_hz: float = 16.0, heading_noise_deg: float = 1.0,
                 beacon_mount_offset_m: tuple[float, float] = (0.0, 0.0),
                 map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 wheel_radius_m: float = 0.1625, seed: int = 0):
        if world.clock.stepped:
            raise ValueError("the wire-level fakes need a real-time world (realtime_factor > 0)")
        links = Path(link_dir) if link_dir is not None else None
        if links is not None:
            links.mkdir(parents=True, exist_ok=True)
        self.world = world
        self.beacon = SimBeacon(world, address=beacon_address, noise_m=beacon_noise_m, rate_hz=beacon_rate_hz,
                                latency_s=0.0, heading_noise_deg=heading_noise_deg,
                                mount_offset_m=beacon_mount_offset_m, map_from_beacon=map_from_beacon)
        self.motion = SimLynxMotion(world, wheel_radius_m=wheel_radius_m)
        self.lynx = FakeLynx(channel, interface=interface, motion=self.motion, clock=world.clock, seed=seed)
        self.lynx.start()
        self.marvelmind = FakeMarvelmind(self._pose, address=beacon_address, rate_hz=beacon_rate_hz,
                                         link_path=None if links is None else links / "marvelmind",
                                         clock=world.clock, seed=seed)
        self.marvelmind.start()
        log.info("sim.can_ready", interface=interface, channel=channel, marvelmind=self.marvelmind.path)

    def _pose(self) -> tuple[float, float, float, float | None] | None:
        fix = self.beacon.latest(max_age_s=1.0)
        if fix is None:
            return None
        heading = None if fix.heading_rad is None else math.degrees(fix.heading_rad)
        return fix.x_m, fix.y_m, fix.z_m, heading

    @property
    def marvelmind_path(self) -> str:
        return self.marvelmind.path

    def close(self) -> None:
        self.marvelmind.stop()
        self.lynx.close()
        self.motion.close()
        self.beacon.close()

    def __enter__(self) -> SimCanDevices:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
