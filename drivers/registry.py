"""Backends by name, imported only when chosen (so ``import huskyloc`` pulls in neither
OpenCV nor MuJoCo nor pyserial)."""

from __future__ import annotations

import importlib
from typing import Any

from drivers.errors import DeviceUnavailableError

__all__ = ["BACKENDS", "load_backend"]

#: kind -> backend name -> "module:Class"
BACKENDS: dict[str, dict[str, str]] = {
    "base": {
        "a200": "drivers.husky.a200:A200Base",
        "a300": "drivers.husky.a300:A300Base",
        "sim": "drivers.sim.devices:SimBase",
    },
    "beacon": {
        "marvelmind": "drivers.marvelmind.reader:MarvelmindBeacon",
        "sim": "drivers.sim.devices:SimBeacon",
    },
    "camera": {
        "v4l2": "drivers.camera.v4l2:V4L2Camera",
        "replay": "drivers.camera.replay:ReplayCamera",
        "sim": "drivers.sim.devices:SimCamera",
    },
}


def load_backend(kind: str, name: str) -> Any:
    """The class registered for ``kind``/``name``; import errors become
    :class:`DeviceUnavailableError` naming the missing extra."""
    try:
        target = BACKENDS[kind][name]
    except KeyError:
        known = ", ".join(sorted(BACKENDS.get(kind, {})))
        raise DeviceUnavailableError(f"unknown {kind} backend {name!r} (known: {known})") from None
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        hint = " (install the [sim] extra)" if module_name.startswith("drivers.sim") else ""
        raise DeviceUnavailableError(f"{kind} backend {name!r} cannot be loaded{hint}: {exc}") from exc
    return getattr(module, class_name)
