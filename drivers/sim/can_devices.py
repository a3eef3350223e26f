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

from collections.abc import Mapping
from pathlib import Path

import structlog

from drivers.fake.lynx import FakeLynx
from drivers.husky.a300 import A300_JOINTS, LynxJoint
from drivers.sim.wire import STALE_TARGET_S, SimPlant, SimWireDevices
from drivers.sim.world import SimWorld

__all__ = ["STALE_TARGET_S", "SimCanDevices", "SimLynxMotion"]

log = structlog.get_logger(__name__)


class SimLynxMotion(SimPlant):
    """A :class:`drivers.fake.lynx.LynxMotion` backed by the simulated robot."""

    def __init__(self, world: SimWorld, *, wheel_radius_m: float = 0.1625,
                 joints: tuple[LynxJoint, ...] = A300_JOINTS):
        self.wheel_radius_m = wheel_radius_m
        self.joints = joints
        super().__init__(world)

    def step(self, demands_radps: Mapping[int, float], dt_s: float) -> Mapping[int, float]:
        sides: dict[str, list[float]] = {"left": [], "right": []}
        for joint in self.joints:
            if joint.node_id in demands_radps:
                sides[joint.side].append(demands_radps[joint.node_id] * joint.direction * self.wheel_radius_m)
        left = sum(sides["left"]) / len(sides["left"]) if sides["left"] else 0.0
        right = sum(sides["right"]) / len(sides["right"]) if sides["right"] else 0.0
        self._drive_sides(left, right)
        wheel_left_mps, wheel_right_mps = self._wheel_speeds()
        speed = {"left": wheel_left_mps, "right": wheel_right_mps}
        return {j.node_id: speed[j.side] / self.wheel_radius_m * j.direction for j in self.joints}


class SimCanDevices(SimWireDevices):
    """Fake Lynx nodes on ``interface:channel`` and a fake Marvelmind (pty), driven by ``world``."""

    def __init__(self, world: SimWorld, channel: str, *, interface: str = "virtual",
                 link_dir: str | Path | None = None, beacon_address: int = 5, beacon_noise_m: float = 0.02,
                 beacon_rate_hz: float = 16.0, heading_noise_deg: float = 1.0,
                 beacon_mount_offset_m: tuple[float, float] = (0.0, 0.0),
                 map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 wheel_radius_m: float = 0.1625, seed: int = 0):
        super().__init__(world, kind="wire-level", link_dir=link_dir, beacon_address=beacon_address,
                         beacon_noise_m=beacon_noise_m, beacon_rate_hz=beacon_rate_hz,
                         heading_noise_deg=heading_noise_deg, beacon_mount_offset_m=beacon_mount_offset_m,
                         map_from_beacon=map_from_beacon)
        self.motion = SimLynxMotion(world, wheel_radius_m=wheel_radius_m)
        self.lynx = FakeLynx(channel, interface=interface, motion=self.motion, clock=world.clock, seed=seed)
        self.lynx.start()
        self._start_marvelmind(address=beacon_address, rate_hz=beacon_rate_hz, seed=seed)
        log.info("sim.can_ready", interface=interface, channel=channel, marvelmind=self.marvelmind.path)

    def _close_base(self) -> None:
        self.lynx.close()
        self.motion.close()
