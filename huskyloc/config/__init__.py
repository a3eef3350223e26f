"""Service configuration: one YAML file loaded into frozen, typed dataclasses.

Resolution (DESIGN.md §7): ``--config FILE``; else ``./config/huskyloc.yaml``; else
``/etc/huskyloc/huskyloc.yaml``. ``--set key.path=value`` overrides single keys (the value is
parsed as YAML). Relative paths inside the file are taken relative to the current directory,
except sim world names, which are looked up in the config file's ``worlds/`` folder.

Modules: :mod:`~huskyloc.config.loading` (reading YAML within limits, overrides, the typed
build), :mod:`~huskyloc.config.device_sections` (``sim``, ``base``, ``beacon``, ``camera``),
:mod:`~huskyloc.config.sections` (the rest, ``view`` included, and :class:`Config`), :mod:`~huskyloc.config.limits`.
"""

from __future__ import annotations

from huskyloc.config.device_sections import (
    A200Config,
    A300Config,
    BaseConfig,
    BeaconConfig,
    CameraConfig,
    SimConfig,
)
from huskyloc.config.loading import ETC_CONFIG, default_config_path, load_config, parse_override, safe_yaml
from huskyloc.config.sections import (
    REPO_CONFIG_DIR,
    CaptureConfig,
    Config,
    ContactConfig,
    FusedConfig,
    LocaliserConfig,
    MapConfig,
    NavConfig,
    PoseConfig,
    TeleopConfig,
    ViewConfig,
)

__all__ = [
    "ETC_CONFIG", "REPO_CONFIG_DIR",
    "A200Config", "A300Config", "BaseConfig", "BeaconConfig", "CameraConfig", "CaptureConfig",
    "Config", "ContactConfig", "FusedConfig", "LocaliserConfig", "MapConfig", "NavConfig", "PoseConfig", "SimConfig",
    "TeleopConfig", "ViewConfig", "default_config_path", "load_config", "parse_override", "safe_yaml",
]
