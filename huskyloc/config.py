"""Service configuration: one YAML file loaded into frozen, typed dataclasses.

Resolution (DESIGN.md §7): ``--config FILE``; else ``./config/huskyloc.yaml``; else
``/etc/huskyloc/huskyloc.yaml``. ``--set key.path=value`` overrides single keys (the value is
parsed as YAML). Relative paths inside the file are taken relative to the current directory,
except sim world names, which are looked up in the config file's ``worlds/`` folder.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from huskyloc.errors import ConfigError
from huskyloc.schema import build, num

__all__ = [
    "A200Config", "A300Config", "BaseConfig", "BeaconConfig", "CameraConfig", "CaptureConfig",
    "Config", "LocaliserConfig", "MapConfig", "NavConfig", "PoseConfig", "SimConfig",
    "TeleopConfig", "default_config_path", "load_config", "parse_override",
]

REPO_CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
ETC_CONFIG = Path("/etc/huskyloc/huskyloc.yaml")


@dataclass(frozen=True)
class SimConfig:
    world: str = "cabin"
    realtime_factor: float = num(1.0, ge=0.0, doc="0 = as fast as possible")
    seed: int = 0
    gl_backend: Literal["auto", "egl", "osmesa"] = "auto"
    beacon_noise_m: float = num(0.02, ge=0.0)
    beacon_rate_hz: float = num(16.0, gt=0.0)
    beacon_latency_s: float = num(0.05, ge=0.0)
    heading_noise_deg: float = num(1.0, ge=0.0)
    odometry_noise: float = num(0.01, ge=0.0, doc="relative wheel-travel noise")
    physics_hz: float = num(100.0, gt=0.0)


@dataclass(frozen=True)
class A200Config:
    url: str = "/dev/husky"
    baudrate: int = num(115200, gt=0)
    track_width_m: float = num(0.555, gt=0.0)
    skid_multiplier: float = num(1.875, gt=0.0, doc="effective track = track * multiplier")
    max_speed_mps: float = num(1.0, gt=0.0)
    max_accel_mps2: float = num(5.0, gt=0.0)
    subscription_hz: float = num(50.0, gt=0.0)
    ack_timeout_s: float = num(0.2, gt=0.0)
    ack_retries: int = num(3, ge=0)
    reconnect_backoff_s: float = num(0.5, gt=0.0)


@dataclass(frozen=True)
class A300Config:
    interface: str = "socketcan"
    channel: str = "vcan0"
    bitrate: int = num(1_000_000, gt=0)
    wheel_radius_m: float = num(0.1651, gt=0.0)
    track_width_m: float = num(0.555, gt=0.0)
    skid_multiplier: float = num(1.875, gt=0.0)
    feedback_timeout_s: float = num(0.5, gt=0.0)


@dataclass(frozen=True)
class BaseConfig:
    backend: Literal["sim", "a200", "a300"] = "sim"
    cmd_timeout_s: float = num(0.25, gt=0.0)
    command_rate_hz: float = num(20.0, ge=10.0)
    max_linear_mps: float = num(1.0, gt=0.0)
    max_angular_radps: float = num(2.0, gt=0.0)
    a200: A200Config = field(default_factory=A200Config)
    a300: A300Config = field(default_factory=A300Config)


@dataclass(frozen=True)
class BeaconConfig:
    backend: Literal["sim", "marvelmind"] = "sim"
    url: str = "/dev/marvelmind"
    baudrate: int = num(115200, gt=0)
    address: int | None = num(None, ge=0, le=255, doc="hedgehog address of the robot")
    max_age_s: float = num(0.5, gt=0.0)
    reconnect_backoff_s: float = num(0.5, gt=0.0)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0)


@dataclass(frozen=True)
class CameraConfig:
    backend: Literal["sim", "v4l2", "replay"] = "sim"
    device: str = "/dev/huskyloc-camera"
    width: int = num(640, gt=0)
    height: int = num(480, gt=0)
    fps: float = num(30.0, gt=0.0)
    fourcc: str = "MJPG"
    replay_dataset: str | None = None
    read_timeout_s: float = num(1.0, gt=0.0)


@dataclass(frozen=True)
class PoseConfig:
    heading_source: Literal["beacon", "imu", "odometry"] = "beacon"
    beacon_offset_m: tuple[float, float] = (0.0, 0.0)
    camera_offset_m: tuple[float, float] = (0.0, 0.0)
    map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_pose_gap_s: float = num(0.25, gt=0.0)


@dataclass(frozen=True)
class MapConfig:
    path: str | None = None
    inflation_margin_m: float = num(0.10, ge=0.0)


@dataclass(frozen=True)
class TeleopConfig:
    input: Literal["joystick", "evdev", "keyboard"] = "joystick"
    device: str = "/dev/input/js0"
    deadman_button: int = num(4, ge=0)
    turbo_button: int = num(5, ge=0)
    axis_linear: int = num(1, ge=0)
    axis_angular: int = num(0, ge=0)
    linear_mps: float = num(0.4, gt=0.0)
    turbo_linear_mps: float = num(1.0, gt=0.0)
    angular_radps: float = num(0.6, gt=0.0)
    turbo_angular_radps: float = num(1.2, gt=0.0)
    input_timeout_s: float = num(0.5, gt=0.0)


@dataclass(frozen=True)
class CaptureConfig:
    trigger_distance_m: float = num(0.10, gt=0.0)
    trigger_angle_deg: float = num(10.0, gt=0.0)
    walk: Literal["random", "coverage"] = "random"
    linear_mps: float = num(0.4, gt=0.0)
    angular_radps: float = num(0.8, gt=0.0)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)


@dataclass(frozen=True)
class LocaliserConfig:
    model: str = "models/model.onnx"
    threads: int = num(0, ge=0, doc="0 = one per core")
    providers: tuple[str, ...] = ("CPUExecutionProvider",)


@dataclass(frozen=True)
class NavConfig:
    pose_source: Literal["localiser", "beacon", "fused"] = "localiser"
    distance_tolerance_m: float = num(0.5, gt=0.0)
    angle_tolerance_deg: float = num(5.0, gt=0.0)
    step_m: float = num(1.0, gt=0.0)
    linear_mps: float = num(0.3, gt=0.0)
    angular_radps: float = num(0.5, gt=0.0)
    max_pose_age_s: float = num(0.5, gt=0.0)
    watchdog_s: float = num(5.0, gt=0.0)


@dataclass(frozen=True)
class Config:
    sim: SimConfig = field(default_factory=SimConfig)
    base: BaseConfig = field(default_factory=BaseConfig)
    beacon: BeaconConfig = field(default_factory=BeaconConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    map: MapConfig = field(default_factory=MapConfig)
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    localiser: LocaliserConfig = field(default_factory=LocaliserConfig)
    nav: NavConfig = field(default_factory=NavConfig)
    #: the file this came from (None: built-in defaults); not a YAML key
    source: str | None = field(default=None, compare=False)

    @property
    def config_dir(self) -> Path:
        return Path(self.source).resolve().parent if self.source else REPO_CONFIG_DIR

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for recording the config used in a dataset or model)."""
        data = dataclasses.asdict(self)
        data.pop("source")
        plain: dict[str, Any] = _plain(data)
        return plain


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def default_config_path() -> Path | None:
    for candidate in (Path("config/huskyloc.yaml"), ETC_CONFIG):
        if candidate.is_file():
            return candidate
    return None


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=3"`` -> (["a", "b"], 3). The value is YAML, so ``true``, ``0.5``, ``[1, 2]``."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("--set", text, "expected key.path=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError("--set", key, f"value is not valid YAML: {exc}") from exc
    return key.strip().split("."), value


def _apply(data: dict[str, Any], keys: list[str], value: Any, source: str) -> None:
    node = data
    for i, key in enumerate(keys[:-1]):
        child = node.setdefault(key, {})
        if not isinstance(child, dict):
            raise ConfigError(source, ".".join(keys[: i + 1]), "is not a mapping")
        node = child
    node[keys[-1]] = value


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load ``path`` (or the default file; built-in defaults if there is none) and apply
    ``--set`` overrides. Raises :class:`ConfigError` naming the file and key."""
    resolved = Path(path) if path is not None else default_config_path()
    data: dict[str, Any] = {}
    source = "<defaults>"
    if resolved is not None:
        source = str(resolved)
        try:
            text = resolved.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from exc
        try:
            loaded = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(source, "", f"invalid YAML: {exc}") from exc
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ConfigError(source, "", "top level must be a mapping")
        data = loaded
    for text in overrides:
        keys, value = parse_override(text)
        _apply(data, keys, value, "--set")
    data.pop("source", None)
    try:
        config = build(Config, data, source)
    except ConfigError as exc:
        # blame the override when the bad key is one that --set gave
        for text in overrides:
            key = text.partition("=")[0].strip()
            if exc.key_path == key or exc.key_path.startswith(key + "."):
                raise ConfigError(f"--set {text}", exc.key_path, exc.message) from None
        raise
    return dataclasses.replace(config, source=str(resolved) if resolved is not None else None)
