"""The one table of backends: kind -> name -> :class:`Backend` (driver class, settings dataclass),
each imported only when chosen (so ``import huskyloc`` pulls in neither OpenCV nor MuJoCo nor
pyserial).

A driver is built from settings by name: the parameters of its constructor, and the fields of
the settings dataclass one of those parameters takes (``A200Base(url, settings: A200Settings)``),
are filled from the configuration by field name (``huskyloc.devices`` does that). Adding a
backend is one line in :data:`BACKENDS`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from drivers.errors import DeviceUnavailableError

__all__ = ["BACKENDS", "Backend", "backend", "load_backend"]


@dataclass(frozen=True)
class Backend:
    """One backend. ``driver`` and ``settings`` are ``"module:Class"`` (imported on use)."""

    driver: str
    #: the frozen dataclass the constructor takes its settings as (None: keyword parameters only)
    settings: str | None = None
    #: the device at the far end runs on the wall clock (a sim world beside it must run in real time)
    wall_clock: bool = False
    #: the constructor parameter naming the device (its config key is blamed for a malformed address)
    address: str | None = None

    def load(self) -> Any:
        """The driver class; an import error becomes :class:`DeviceUnavailableError`."""
        return _import(self.driver)

    def load_settings(self) -> type[Any] | None:
        return None if self.settings is None else _import(self.settings)


#: kind -> backend name -> its driver
BACKENDS: dict[str, dict[str, Backend]] = {
    "base": {
        "a200": Backend("drivers.husky.a200:A200Base", "drivers.husky.a200:A200Settings", wall_clock=True,
                        address="url"),
        "a300": Backend("drivers.husky.a300:A300Base", "drivers.husky.a300_params:A300Params", wall_clock=True,
                        address="channel"),
        "sim": Backend("drivers.sim.devices:SimBase"),
    },
    "beacon": {
        "marvelmind": Backend("drivers.marvelmind.reader:MarvelmindBeacon", wall_clock=True, address="url"),
        "replay": Backend("drivers.marvelmind.replay:DatasetReplayBeacon", address="dataset"),
        "sim": Backend("drivers.sim.devices:SimBeacon"),
    },
    "camera": {
        "v4l2": Backend("drivers.camera.v4l2:V4L2Camera", wall_clock=True, address="device"),
        "replay": Backend("drivers.camera.replay:ReplayCamera", address="dataset"),
        "sim": Backend("drivers.sim.devices:SimCamera"),
    },
}


def backend(kind: str, name: str) -> Backend:
    """The entry for ``kind``/``name``; raises :class:`DeviceUnavailableError` for an unknown one."""
    try:
        return BACKENDS[kind][name]
    except KeyError:
        known = ", ".join(sorted(BACKENDS.get(kind, {})))
        raise DeviceUnavailableError(f"unknown {kind} backend {name!r} (known: {known})") from None


def load_backend(kind: str, name: str) -> Any:
    """The class registered for ``kind``/``name``; import errors become
    :class:`DeviceUnavailableError` naming the missing extra."""
    entry = backend(kind, name)
    try:
        return entry.load()
    except DeviceUnavailableError as exc:
        raise DeviceUnavailableError(f"{kind} backend {name!r} {exc}") from exc.__cause__


def _import(target: str) -> Any:
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        hint = " (install the [sim] extra)" if module_name.startswith("drivers.sim") else ""
        raise DeviceUnavailableError(f"cannot be loaded{hint}: {exc}") from exc
    return getattr(module, class_name)
