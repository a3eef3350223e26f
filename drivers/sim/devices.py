"""The three device contracts over one :class:`~drivers.sim.world.SimWorld`.

- :class:`SimBase`: the physics consumes :meth:`Base.current_command` every step, so the
  command timeout and the e-stop latch hold in sim time; a collision stops the robot, sets
  ``status().collision`` and latches the e-stop (``"collision"``) until released.
- :class:`SimBeacon`: a fix every ``1/rate_hz`` of sim time, measured from the true pose
  (beacon mounting offset applied) plus Gaussian noise, delivered ``latency_s`` later with
  ``t_mono_s`` = arrival time on the sim clock and ``t_device_s`` = measurement time.
- :class:`SimCamera`: frames exist at multiples of ``1/fps``; :meth:`read` returns the newest
  one not yet read (waiting on the sim clock for the next if need be), rendered at the robot's
  true pose *at the frame's time*, stamped with that time. With ``follow`` (a
  :class:`~drivers.sim.pose_link.PoseFollower`) that pose is the one another process's world
  publishes (``huskyloc sim devices``); no pose for the frame's time within the read's timeout
  is a timeout, never an image of a stale pose. The pose is taken when the frame is read; the
  image is rendered when somebody first looks at ``frame.image_bgr`` (:class:`LazyFrame`):
  capture evaluates its trigger on the pose alone, and most frames trigger nothing.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from drivers.contracts import DEFAULT_CMD_TIMEOUT_S, Base, Beacon, Camera
from drivers.geometry import beacon_from_map, wrap_angle
from drivers.sim.world import SimWorld
from drivers.types import BaseStatus, BeaconFix, Frame, Odometry

if TYPE_CHECKING:
    from drivers.sim.pose_link import PoseFollower

__all__ = ["LazyFrame", "SimBase", "SimBeacon", "SimCamera"]

SIM_BATTERY_V = 26.4


class SimBase(Base):
    """The simulated Husky base."""

    def __init__(self, world: SimWorld, *, cmd_timeout_s: float = DEFAULT_CMD_TIMEOUT_S):
        super().__init__(cmd_timeout_s=cmd_timeout_s, clock=world.clock)
        self.world = world
        world.attach_command_source(self.current_command)
        world.add_collision_listener(self._on_collision)

    def _on_collision(self, hits: list[str]) -> None:
        self._latch_estop("collision")

    def info(self) -> dict[str, object]:
        return {"backend": type(self).__name__, "world": self.world.spec.name, "source": self.world.spec.source,
                "seed": self.world.options.seed, "realtime_factor": self.world.clock.realtime_factor}

    def odometry(self) -> Odometry:
        self.world.sync()
        robot = self.world.robot
        odom = robot.odom
        return Odometry(x_m=odom.x_m, y_m=odom.y_m, yaw_rad=odom.yaw_rad, t_mono_s=odom.t_mono_s,
                        linear_mps=robot.wheel_linear_mps, angular_radps=robot.wheel_angular_radps)

    def wheel_travel_m(self) -> tuple[float, float]:
        """Total (left, right) wheel travel as the encoders report it (noisy)."""
        self.world.sync()
        left, right = self.world.robot.wheel_travel_m
        return left, right

    def status(self) -> BaseStatus:
        self.world.sync()
        return BaseStatus(connected=not self.closed, estop_latched=self.estop_latched,
                          collision=self.world.robot.blocked, battery_v=SIM_BATTERY_V,
                          faults=("collision",) if self.world.robot.blocked else (),
                          t_mono_s=self.clock.monotonic())

    def _close(self) -> None:
        self.world.remove_collision_listener(self._on_collision)
        self.world.attach_command_source(None)


class SimBeacon(Beacon):
    """A simulated Marvelmind hedgehog on the robot."""

    def __init__(self, world: SimWorld, *, address: int | None = None, noise_m: float = 0.02,
                 rate_hz: float = 16.0, latency_s: float = 0.05, heading_noise_deg: float = 1.0,
                 mount_offset_m: tuple[float, float] = (0.0, 0.0), height_m: float = 0.6,
                 map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        super().__init__(address=address, clock=world.clock)
        self.world = world
        self.fix_address = 5 if address is None else address
        self.noise_m = noise_m
        self.period_s = 1.0 / rate_hz
        self.latency_s = latency_s
        self.heading_noise_rad = math.radians(heading_noise_deg)
        self.mount_offset_m = mount_offset_m
        self.height_m = height_m
        self.map_from_beacon = map_from_beacon
        self._rng = world.rng("beacon")
        self._next_measure_s = world.physics_time_s
        self._in_flight: list[BeaconFix] = []
        self.fixes_published = 0
        world.add_step_listener(self._on_step)

    def _on_step(self, t_s: float) -> None:
        while self._next_measure_s <= t_s + 1e-9:
            self._in_flight.append(self._measure(self._next_measure_s))
            self._next_measure_s += self.period_s
        while self._in_flight and self._in_flight[0].t_mono_s <= t_s + 1e-9:
            self._publish(self._in_flight.pop(0))
            self.fixes_published += 1

    def _measure(self, t_s: float) -> BeaconFix:
        pose = self.world.pose_at(t_s)
        # reported in the beacon system's frame, as a hedgehog at mount_offset_m would
        x_m, y_m, heading_rad = beacon_from_map(pose.x_m, pose.y_m, pose.yaw_rad, mount_offset_m=self.mount_offset_m,
                                                map_from_beacon=self.map_from_beacon)
        noise = self._rng.normal(0.0, self.noise_m, 2) if self.noise_m > 0 else np.zeros(2)
        heading_noise = float(self._rng.normal(0.0, self.heading_noise_rad)) if self.heading_noise_rad > 0 else 0.0
        return BeaconFix(x_m=x_m + float(noise[0]), y_m=y_m + float(noise[1]),
                         z_m=self.height_m, heading_rad=wrap_angle(heading_rad + heading_noise),
                         valid=True, address=self.fix_address, t_device_s=t_s, t_mono_s=t_s + self.latency_s)

    def latest(self, max_age_s: float, address: int | None = None) -> BeaconFix | None:
        self.world.sync()
        return super().latest(max_age_s, address)

    def _close(self) -> None:
        self.world.remove_step_listener(self._on_step)


class LazyFrame(Frame):
    """A :class:`~drivers.types.Frame` whose image is rendered on first access of ``image_bgr``
    (once; later accesses return the same array). ``render`` must still work then: read the
    frame before the world closes."""

    __slots__ = ("_image", "_render")
    _image: npt.NDArray[np.uint8] | None
    _render: Callable[[], npt.NDArray[np.uint8]]

    def __init__(self, render: Callable[[], npt.NDArray[np.uint8]], *, t_mono_s: float, seq: int):
        # Frame is frozen: set the fields the way its own generated __init__ does
        object.__setattr__(self, "_render", render)
        object.__setattr__(self, "_image", None)
        object.__setattr__(self, "t_mono_s", t_mono_s)
        object.__setattr__(self, "seq", seq)

    @property
    def image_bgr(self) -> npt.NDArray[np.uint8]:
        image: npt.NDArray[np.uint8] | None = self._image
        if image is None:
            image = self._render()
            object.__setattr__(self, "_image", image)
        return image

    @property
    def rendered(self) -> bool:
        return self._image is not None


class SimCamera(Camera):
    """The robot's camera, rendered by MuJoCo."""

    def __init__(self, world: SimWorld, *, width: int | None = None, height: int | None = None,
                 fps: float = 30.0, follow: PoseFollower | None = None):
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        super().__init__(clock=world.clock)
        self.world = world
        self.follow = follow
        if follow is not None:
            from drivers.sim.pose_link import wall_minus_sim_s

            # refuses a non-real-time world
            self._wall_minus_sim_s = wall_minus_sim_s(world.clock, world.options.wall_clock)
        self.width = width or world.spec.camera.width
        self.height = height or world.spec.camera.height
        self.period_s = 1.0 / fps
        self._last_index: int | None = None
        self._seq = 0
        self._lock = threading.Lock()

    def _grab(self, timeout_s: float) -> Frame | None:
        if self.closed:
            return None  # a closed camera gives no frame (as V4L2Camera): read() times out
        with self._lock:
            deadline_s = self.clock.monotonic() + timeout_s
            while True:
                t_frame_s = self._next_frame_s(deadline_s - self.clock.monotonic())
                if t_frame_s is None:
                    return None
                if self.follow is None:
                    pose = self.world.pose_at(t_frame_s)
                    x_m, y_m, yaw_rad = pose.x_m, pose.y_m, pose.yaw_rad
                    break
                linked = self.follow.pose_at(t_frame_s + self._wall_minus_sim_s,
                                             deadline_s - self.clock.monotonic())
                if linked is not None:
                    x_m, y_m, yaw_rad = linked.x_m, linked.y_m, linked.yaw_rad
                    break
                if self.clock.monotonic() >= deadline_s:
                    # its pose may be on its way: the frame stays unread, so that a poll that
                    # comes before the next frame is due gets it (a real camera keeps it too)
                    self._last_index = round(t_frame_s / self.period_s) - 1
                    return None
                # no pose is known for that frame (it predates the link's history, or falls in
                # a gap of it): drop it rather than render a guess, and take the next one
                self.frames_dropped += 1
            frame = LazyFrame(functools.partial(self.world.render, x_m, y_m, yaw_rad, width=self.width,
                                                height=self.height), t_mono_s=t_frame_s, seq=self._seq)
            self._seq += 1
            return frame

    def _next_frame_s(self, timeout_s: float) -> float | None:
        """The time of the newest frame not yet read, waiting for it if need be (lock held)."""
        index = math.floor(self.clock.monotonic() / self.period_s + 1e-9)
        if self._last_index is not None and index <= self._last_index:
            wait_s = (self._last_index + 1) * self.period_s - self.clock.monotonic()
            if wait_s > timeout_s:
                self.clock.sleep(max(timeout_s, 0.0))
                return None
            self.clock.sleep(max(wait_s, 0.0))
            index = max(self._last_index + 1, math.floor(self.clock.monotonic() / self.period_s + 1e-9))
        if self._last_index is not None and index > self._last_index + 1:
            self.frames_dropped += index - self._last_index - 1
        self._last_index = index
        return index * self.period_s

    def _close(self) -> None:
        if self.follow is not None:
            self.follow.close()
