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
    raise ConfigError(config.source or "<defaults>", "base.backend", "a200 backend not built yet")


def _build_a300(config: Config, world: Any, clock: Clock) -> Base:
    raise ConfigError(config.source or "<defaults>", "base.backend", "a300 backend not built yet")


def _build_marvelmind(config: Config, world: Any, clock: Clock) -> Beacon:
    raise ConfigError(config.source or "<defaults>", "beacon.backend", "marvelmind backend not built yet")


def _build_v4l2(config: Config, world: Any, clock: Clock) -> Camera:
    raise ConfigError(config.source or "<defaults>", "camera.backend", "v4l2 backend not built yet")


def _build_replay(config: Config, world: Any, clock: Clock) -> Camera:
    raise ConfigError(config.source or "<defaults>", "camera.backend", "replay backend not built yet")


def _build_sim_base(config: Config, world: Any, clock: Clock) -> Base:
    raise ConfigError(config.source or "<defaults>", "base.backend", "sim backend not built yet")


def _build_sim_beacon(config: Config, world: Any, clock: Clock) -> Beacon:
    raise ConfigError(config.source or "<defaults>", "beacon.backend", "sim backend not built yet")


def _build_sim_camera(config: Config, world: Any, clock: Clock) -> Camera:
    raise ConfigError(config.source or "<defaults>", "camera.backend", "sim backend not built yet")


def _open_sim_world(config: Config) -> Any:
    """The one simulated world behind every ``sim`` backend (owned by drivers.sim)."""
    raise ConfigError(config.source or "<defaults>", "sim", "simulator not built yet")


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
            world = _open_sim_world(config)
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
