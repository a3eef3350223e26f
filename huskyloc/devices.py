"""Open the configured devices (base, beacon, camera) by backend name.

``with open_devices(config) as devices: devices.base.set_velocity(...)``. When any backend is
``sim``, one simulated world backs all the sim devices (DESIGN.md §3), and ``devices.clock``
is the world's clock (which may run faster than real time); otherwise it is the system clock.
Closing zeroes the base first (DESIGN.md §8.1).

Which class a backend is, and which settings dataclass it takes, is :data:`drivers.registry.BACKENDS`
(the one table). Its constructor's parameters, and the fields of that settings dataclass, are
filled from the config **by name**: from the backend's own section (``base.a200``), then its
kind's section (``base``); :data:`CONFIG_KEYS` lists the few whose key is named otherwise.
Every backend's arguments are built, and bad ones reported as :class:`ConfigError` naming the
key, before the first device opens.
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Base, Beacon, Camera
from drivers.errors import BadAddressError, DeviceUnavailableError
from drivers.registry import Backend, backend
from huskyloc.config import Config
from huskyloc.errors import ConfigError

__all__ = ["CONFIG_KEYS", "Devices", "DriveDevices", "backend_arguments", "open_devices"]

log = structlog.get_logger(__name__)

KINDS = ("camera", "beacon", "base")  # the opening order: base last opened, first closed


@dataclass
class Devices:
    """What :func:`open_devices` opened; a kind not asked for is None."""

    base: Base | None
    beacon: Beacon | None
    camera: Camera | None
    clock: Clock
    #: the simulated world when any backend is ``sim`` (a ``drivers.sim`` object), else None
    world: Any = None

    def driving(self) -> DriveDevices:
        """The devices with the base required (a verb that moves the robot opened it)."""
        if self.base is None:
            raise DeviceUnavailableError("no base was opened (open_devices(..., base=False))")
        return DriveDevices(self.base, self.beacon, self.camera, self.clock, self.world)

    def require_camera(self) -> Camera:
        if self.camera is None:
            raise DeviceUnavailableError("no camera was opened (open_devices(..., camera=False))")
        return self.camera


@dataclass(frozen=True)
class DriveDevices:
    """:class:`Devices` with the base present, so the type says so."""

    base: Base
    beacon: Beacon | None
    camera: Camera | None
    clock: Clock
    world: Any = None

    def require_camera(self) -> Camera:
        if self.camera is None:
            raise DeviceUnavailableError("no camera was opened (open_devices(..., camera=False))")
        return self.camera


#: a config value that is not one key: computed from the config (and the sim world) at opening
Computed = Callable[[Config, Any], Any]

#: (kind, backend) -> constructor parameter or settings field -> the config key it comes from,
#: where that is not the same name in the backend's or its kind's section
CONFIG_KEYS: dict[tuple[str, str], dict[str, str | Computed]] = {
    ("base", "a200"): {"encoder_hz": "base.a200.subscription_hz"},
    ("beacon", "sim"): {"noise_m": "sim.beacon_noise_m", "rate_hz": "sim.beacon_rate_hz",
                        "latency_s": "sim.beacon_latency_s", "heading_noise_deg": "sim.heading_noise_deg",
                        "mount_offset_m": "pose.beacon_offset_m", "map_from_beacon": "pose.map_from_beacon"},
    ("beacon", "replay"): {"dataset": "beacon.replay_dataset", "speed": "beacon.replay_speed",
                           "loop": "beacon.replay_loop", "mount_offset_m": "pose.beacon_offset_m",
                           "map_from_beacon": "pose.map_from_beacon", "heading_offset_deg": "pose.heading_offset_deg"},
    ("camera", "replay"): {"dataset": "camera.replay_dataset", "speed": "camera.replay_speed",
                           "loop": "camera.replay_loop"},
    ("camera", "sim"): {"follow": lambda config, world: _pose_follower(config, world)},
}


def _pose_follower(config: Config, world: Any) -> Any:
    """``camera.sim_follow``: render at the pose another process's world publishes."""
    if config.camera.sim_follow is None:
        return None
    from drivers.sim.pose_link import PoseFollower

    try:  # the world name guards against rendering one room at another's poses
        return PoseFollower(config.camera.sim_follow, world=world.spec.name)
    except (ValueError, OSError) as exc:
        raise ConfigError(_source(config), "camera.sim_follow", str(exc)) from exc


def _source(config: Config) -> str:
    return config.source or "<defaults>"


def _get(config: Config, key_path: str) -> Any:
    value: Any = config
    for part in key_path.split("."):
        value = getattr(value, part)
    return value


def _sections(config: Config, kind: str, name: str) -> list[tuple[str, Any]]:
    """Where a backend's settings are, first match wins: ``base.a200``, then ``base``."""
    section = getattr(config, kind)
    own = getattr(section, name, None)
    found = [(f"{kind}.{name}", own)] if dataclasses.is_dataclass(own) else []
    return [*found, (kind, section)]


class _Lookup:
    """One backend's values by name, remembering each one's key (to blame it)."""

    def __init__(self, config: Config, kind: str, name: str):
        self.config = config
        self.sections = _sections(config, kind, name)
        self.renamed = CONFIG_KEYS.get((kind, name), {})
        self.keys: dict[str, str] = {}
        self.computed: dict[str, Computed] = {}

    def find(self, name: str) -> tuple[bool, Any]:
        """(found, value) of ``name``; a computed value is resolved at opening."""
        renamed = self.renamed.get(name)
        if callable(renamed):
            self.computed[name] = renamed
            return True, None
        if renamed is not None:
            self.keys[name] = renamed
            return True, _get(self.config, renamed)
        for path, section in self.sections:
            if hasattr(section, name):
                self.keys[name] = f"{path}.{name}"
                return True, getattr(section, name)
        return False, None

    def key(self, name: str) -> str:
        return self.keys.get(name, self.sections[0][0])


def _settings(cls: type[Any], lookup: _Lookup) -> Any:
    values = {}
    for f in dataclasses.fields(cls):
        found, value = lookup.find(f.name)
        if found:
            values[f.name] = value
    try:
        return cls(**values)
    except ValueError as exc:  # "field: why" (drivers.link.Backoff and the settings' own checks)
        head, sep, rest = str(exc).partition(": ")
        if sep and head in values:
            raise ConfigError(_source(lookup.config), lookup.key(head), rest) from None
        raise ConfigError(_source(lookup.config), lookup.sections[0][0], str(exc)) from None


@dataclass
class _Plan:
    """A backend ready to open: its class and its arguments (computed ones still to resolve)."""

    kind: str
    name: str
    entry: Backend
    driver: Any
    arguments: dict[str, Any]
    lookup: _Lookup


def _plan(config: Config, kind: str, name: str) -> _Plan:
    entry = backend(kind, name)
    driver = entry.load()
    settings_cls = entry.load_settings()
    lookup = _Lookup(config, kind, name)
    # only a driver with a settings dataclass needs its hints resolved (others may name types
    # imported for type checking only)
    hints = typing.get_type_hints(driver.__init__) if settings_cls is not None else {}
    arguments: dict[str, Any] = {}
    for pname, param in inspect.signature(driver).parameters.items():
        if pname in ("clock", "world") or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
            continue
        hint = hints.get(pname)
        if settings_cls is not None and (hint is settings_cls or settings_cls in typing.get_args(hint)):
            arguments[pname] = _settings(settings_cls, lookup)
            continue
        found, value = lookup.find(pname)
        if found and pname not in lookup.computed:
            arguments[pname] = value
        if param.default is param.empty and arguments.get(pname) is None:  # camera.replay_dataset: null
            raise ConfigError(_source(config), lookup.key(pname), f"the {name} {kind} backend needs this set")
    return _Plan(kind, name, entry, driver, arguments, lookup)


def backend_arguments(config: Config, kind: str, name: str) -> dict[str, Any]:
    """The constructor arguments ``open_devices`` would pass to ``kind``/``name`` (without the
    clock, the world and computed ones); raises :class:`ConfigError` naming a bad key."""
    return dict(_plan(config, kind, name).arguments)


def _open(plan: _Plan, world: Any, clock: Clock) -> Any:
    arguments = dict(plan.arguments)
    parameters = inspect.signature(plan.driver).parameters
    if "clock" in parameters:
        arguments["clock"] = clock
    if "world" in parameters:
        arguments["world"] = world
    made = []
    for pname, compute in plan.lookup.computed.items():
        arguments[pname] = compute(plan.lookup.config, world)
        made.append(arguments[pname])
    try:
        return plan.driver(**arguments)
    except BadAddressError as exc:  # a malformed address never opens: a config mistake
        key = plan.lookup.key(plan.entry.address or "")
        raise ConfigError(_source(plan.lookup.config), key, str(exc)) from exc
    except BaseException:
        for value in made:
            if hasattr(value, "close"):
                value.close()
        raise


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


@contextmanager
def open_devices(config: Config, *, base: bool = True, beacon: bool = True,
                 camera: bool = True) -> Iterator[Devices]:
    """Open the devices asked for; everything opened is closed (base first) on exit."""
    wanted = {"base": base, "beacon": beacon, "camera": camera}
    plans = {kind: _plan(config, kind, getattr(config, kind).backend) for kind in KINDS if wanted[kind]}
    with ExitStack() as stack:
        world = None
        clock: Clock = SYSTEM_CLOCK
        if any(plan.name == "sim" for plan in plans.values()):
            # a camera following `sim devices` runs on its wall-clock poses too
            follows = "camera" in plans and plans["camera"].name == "sim" and config.camera.sim_follow is not None
            world = _open_sim_world(config, beside_wall_clock=follows or any(
                plan.entry.wall_clock for plan in plans.values()))
            if hasattr(world, "close"):
                stack.callback(world.close)
            clock = getattr(world, "clock", SYSTEM_CLOCK)
        opened: dict[str, Any] = dict.fromkeys(KINDS)
        for kind, plan in plans.items():
            device = _open(plan, world, clock)
            stack.callback(device.close)
            opened[kind] = device
            log.info("devices.opened", kind=kind, backend=plan.name)
        yield Devices(base=opened["base"], beacon=opened["beacon"], camera=opened["camera"],
                      clock=clock, world=world)
