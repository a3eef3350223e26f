"""Open the configured devices (base, beacon, camera) by backend name.

``with open_devices(config) as devices: devices.base.set_velocity(...)``. When any backend is
``sim``, one simulated world backs all the sim devices (DESIGN.md §3), and ``devices.clock``
is the world's clock (which may run faster than real time); otherwise it is the system clock.
Closing zeroes the base first (DESIGN.md §8.1).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Base, Beacon, Camera
from huskyloc.config import Config
from huskyloc.errors import ConfigError

__all__ = ["Devices", "open_devices"]

log = structlog.get_logger(__name__)


@dataclass
class Devices:
    base: Base | None
    beacon: Beacon | None
    camera: Camera | None
    clock: Clock
    #: the simulated world when any backend is ``sim`` (a ``drivers.sim`` object), else None
    world: Any = None


Builder = Callable[[Config, Any, Clock], Any]


def _build_a200(config: Config, world: Any, clock: Clock) -> Base:
    from drivers.husky.a200 import A200Base, A200Settings  # imports pyserial: only when chosen

    base, a200 = config.base, config.base.a200
    settings = A200Settings(
        baudrate=a200.baudrate, track_width_m=a200.track_width_m, skid_multiplier=a200.skid_multiplier,
        max_speed_mps=a200.max_speed_mps, max_accel_mps2=a200.max_accel_mps2,
        max_linear_mps=base.max_linear_mps, max_angular_radps=base.max_angular_radps,
        encoder_hz=round(a200.subscription_hz), safety_hz=a200.safety_hz, status_hz=a200.status_hz,
        command_rate_hz=base.command_rate_hz, ack_timeout_s=a200.ack_timeout_s, ack_retries=a200.ack_retries,
        ack_match=a200.ack_match, connect_timeout_s=a200.connect_timeout_s,
        reconnect_backoff_s=a200.reconnect_backoff_s, reconnect_backoff_max_s=a200.reconnect_backoff_max_s,
        silence_timeout_s=a200.silence_timeout_s, jump_guard_m=a200.jump_guard_m)
    return A200Base(a200.url, settings, cmd_timeout_s=base.cmd_timeout_s, clock=clock)


def _build_a300(config: Config, world: Any, clock: Clock) -> Base:
    from drivers.husky.a300 import A300Base, A300Params  # imports python-can

    base, a300 = config.base, config.base.a300
    params = A300Params(
        wheel_radius_m=a300.wheel_radius_m, track_width_m=a300.track_width_m,
        skid_multiplier=a300.skid_multiplier, max_linear_mps=base.max_linear_mps,
        max_angular_radps=base.max_angular_radps, max_accel_mps2=a300.max_accel_mps2,
        command_rate_hz=base.command_rate_hz, feedback_timeout_s=a300.feedback_timeout_s,
        protection_period_s=a300.protection_period_s, estop_flag_bit=a300.estop_flag_bit,
        feedback_sign=a300.feedback_sign, reconnect_backoff_s=a300.reconnect_backoff_s,
        connect_timeout_s=a300.connect_timeout_s)
    return A300Base(a300.interface, a300.channel, params=params, bus_kwargs={"bitrate": a300.bitrate},
                    cmd_timeout_s=base.cmd_timeout_s, clock=clock)


def _build_marvelmind(config: Config, world: Any, clock: Clock) -> Beacon:
    from drivers.errors import DeviceUnavailableError
    from drivers.marvelmind.reader import MarvelmindBeacon  # imports pyserial: only when chosen

    cfg = config.beacon
    try:
        return MarvelmindBeacon(
            cfg.url, address=cfg.address, baudrate=cfg.baudrate, clock=clock,
            read_timeout_s=cfg.read_timeout_s, stall_limit_s=cfg.stall_limit_s,
            silence_warn_s=cfg.silence_warn_s, reconnect_backoff_s=cfg.reconnect_backoff_s,
            reconnect_backoff_max_s=cfg.reconnect_backoff_max_s,
            latency_compensation=cfg.latency_compensation, ack_user_frames=cfg.ack_user_frames,
        )
    except DeviceUnavailableError as exc:  # only a URL that can never open is refused here
        raise ConfigError(config.source or "<defaults>", "beacon.url", str(exc)) from exc


def _build_v4l2(config: Config, world: Any, clock: Clock) -> Camera:
    from drivers.registry import load_backend

    cam = config.camera
    if cam.reconnect_backoff_max_s < cam.reconnect_backoff_s:
        raise ConfigError(config.source or "<defaults>", "camera.reconnect_backoff_max_s",
                          f"must be >= camera.reconnect_backoff_s ({cam.reconnect_backoff_s})")
    if len(cam.fourcc) != 4 or not cam.fourcc.isascii():
        raise ConfigError(config.source or "<defaults>", "camera.fourcc",
                          f"expected 4 ASCII characters such as MJPG or YUYV, got {cam.fourcc!r}")
    camera: Camera = load_backend("camera", "v4l2")(
        cam.device, width=cam.width, height=cam.height, fps=cam.fps, fourcc=cam.fourcc,
        buffers=cam.buffers, strict_mode=cam.strict_mode, timestamp=cam.timestamp,
        reconnect_backoff_s=cam.reconnect_backoff_s, reconnect_backoff_max_s=cam.reconnect_backoff_max_s,
        grab_timeout_s=cam.grab_timeout_s, clock=clock)
    return camera


def _build_replay(config: Config, world: Any, clock: Clock) -> Camera:
    from drivers.registry import load_backend

    cam = config.camera
    if not cam.replay_dataset:
        raise ConfigError(config.source or "<defaults>", "camera.replay_dataset",
                          "the replay backend needs a dataset directory")
    camera: Camera = load_backend("camera", "replay")(
        cam.replay_dataset, speed=cam.replay_speed, loop=cam.replay_loop, clock=clock)
    return camera


def _build_sim_base(config: Config, world: Any, clock: Clock) -> Base:
    from drivers.sim.devices import SimBase

    return SimBase(world, cmd_timeout_s=config.base.cmd_timeout_s)


def _build_sim_beacon(config: Config, world: Any, clock: Clock) -> Beacon:
    from drivers.sim.devices import SimBeacon

    sim = config.sim
    return SimBeacon(world, address=config.beacon.address, noise_m=sim.beacon_noise_m,
                     rate_hz=sim.beacon_rate_hz, latency_s=sim.beacon_latency_s,
                     heading_noise_deg=sim.heading_noise_deg, mount_offset_m=config.pose.beacon_offset_m,
                     map_from_beacon=config.pose.map_from_beacon)


def _build_sim_camera(config: Config, world: Any, clock: Clock) -> Camera:
    from drivers.sim.devices import SimCamera

    cam = config.camera
    if cam.sim_follow is None:
        return SimCamera(world, width=cam.width, height=cam.height, fps=cam.fps)
    from drivers.sim.pose_link import PoseFollower

    try:  # the world name guards against rendering one room at another's poses
        follow = PoseFollower(cam.sim_follow, world=world.spec.name)
    except (ValueError, OSError) as exc:
        raise ConfigError(config.source or "<defaults>", "camera.sim_follow", str(exc)) from exc
    try:
        return SimCamera(world, width=cam.width, height=cam.height, fps=cam.fps, follow=follow)
    except BaseException:
        follow.close()
        raise


#: backends whose far end (a serial or CAN device, ``sim devices``, a camera) runs on the wall clock
_WALL_CLOCK_BACKENDS = frozenset({"a200", "a300", "marvelmind", "v4l2"})


def _open_sim_world(config: Config, *, beside_wall_clock: bool = False) -> Any:
    """The one simulated world behind every ``sim`` backend (owned by drivers.sim). Beside a
    wall-clock device it runs in real time: a stepped clock (``realtime_factor`` 0) would race
    ahead of the serial drivers (issue 11: 397 s of sim time in 59 s, stale poses all along)."""
    from huskyloc.simworld import open_sim_world

    factor = None
    if beside_wall_clock and config.sim.realtime_factor != 1.0:
        log.warning("sim.world_realtime", realtime_factor=config.sim.realtime_factor, using=1.0,
                    reason="a wall-clock device (serial, CAN, V4L2) is open beside the sim ones")
        factor = 1.0
    return open_sim_world(config, realtime_factor=factor)


BUILDERS: dict[tuple[str, str], Builder] = {
    ("base", "a200"): _build_a200,
    ("base", "a300"): _build_a300,
    ("base", "sim"): _build_sim_base,
    ("beacon", "marvelmind"): _build_marvelmind,
    ("beacon", "sim"): _build_sim_beacon,
    ("camera", "v4l2"): _build_v4l2,
    ("camera", "replay"): _build_replay,
    ("camera", "sim"): _build_sim_camera,
}


@contextmanager
def open_devices(config: Config, *, base: bool = True, beacon: bool = True,
                 camera: bool = True) -> Iterator[Devices]:
    """Open the devices asked for; everything opened is closed (base first) on exit."""
    wanted = {"base": (base, config.base.backend), "beacon": (beacon, config.beacon.backend),
              "camera": (camera, config.camera.backend)}
    with ExitStack() as stack:
        world = None
        clock: Clock = SYSTEM_CLOCK
        if any(on and backend == "sim" for on, backend in wanted.values()):
            # a camera following `sim devices` runs on its wall-clock poses too
            follows = camera and config.camera.backend == "sim" and config.camera.sim_follow is not None
            world = _open_sim_world(config, beside_wall_clock=follows or any(
                on and backend in _WALL_CLOCK_BACKENDS for on, backend in wanted.values()))
            if hasattr(world, "close"):
                stack.callback(world.close)
            clock = getattr(world, "clock", SYSTEM_CLOCK)
        opened: dict[str, Any] = {}
        for kind in ("camera", "beacon", "base"):  # base last opened, first closed
            on, backend = wanted[kind]
            if not on:
                opened[kind] = None
                continue
            device = BUILDERS[(kind, backend)](config, world, clock)
            stack.callback(device.close)
            opened[kind] = device
            log.info("devices.opened", kind=kind, backend=backend)
        yield Devices(base=opened["base"], beacon=opened["beacon"], camera=opened["camera"],
                      clock=clock, world=world)
