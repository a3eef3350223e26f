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
    "Config", "FusedConfig", "LocaliserConfig", "MapConfig", "NavConfig", "PoseConfig", "SimConfig",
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
    max_linear_accel_mps2: float = num(1.0, gt=0.0)
    max_angular_accel_radps2: float = num(3.0, gt=0.0)
    #: (x_m, y_m, yaw_deg) of the robot at start; None: the world file's robot.start
    start: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class A200Config:
    url: str = "/dev/husky"  # anything serial_for_url opens: /dev/..., hwgrep://067b:2303, spy://...
    baudrate: int = num(115200, gt=0)
    track_width_m: float = num(0.555, gt=0.0)
    skid_multiplier: float = num(1.875, gt=0.0, doc="effective track = track * multiplier")
    max_speed_mps: float = num(1.0, gt=0.0, doc="per side; also sent as SET_MAX_SPEED")
    max_accel_mps2: float = num(5.0, gt=0.0, doc="ramp sent with every command and as SET_MAX_ACCEL")
    subscription_hz: float = num(50.0, ge=1.0, le=1000.0, doc="encoder stream, rounded to whole Hz")
    safety_hz: int = num(10, ge=1, le=1000, doc="safety flags stream (e-stop latency)")
    status_hz: int = num(1, ge=1, le=1000, doc="system status and power streams")
    ack_timeout_s: float = num(0.2, gt=0.0)
    ack_retries: int = num(3, ge=0)
    ack_match: Literal["type", "any"] = "type"  # "any": the firmware does not echo the ACKed type
    connect_timeout_s: float = num(5.0, gt=0.0, doc="start-up must succeed within this")
    reconnect_backoff_s: float = num(0.5, gt=0.0)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0)
    silence_timeout_s: float = num(1.0, gt=0.0, doc="no frame this long: disconnected, reopen the port")
    jump_guard_m: float = num(0.165, gt=0.0, doc="larger encoder steps are glitches (plus max-speed travel)")


@dataclass(frozen=True)
class A300Config:
    interface: str = "socketcan"  # any python-can interface name: socketcan, virtual, slcan, pcan, ...
    channel: str = "vcan0"
    bitrate: int = num(1_000_000, gt=0, doc="passed to adapters that set it; socketcan ignores it")
    wheel_radius_m: float = num(0.1625, gt=0.0)
    track_width_m: float = num(0.562, gt=0.0)
    skid_multiplier: float = num(1.75, gt=0.0, doc="effective track = track * multiplier")
    max_accel_mps2: float = num(4.0, gt=0.0, doc="limits speeding up only; stops are immediate")
    feedback_timeout_s: float = num(0.5, gt=0.0, doc="a node silent this long: disconnected, odometry stale")
    protection_period_s: float = num(1.0, gt=0.0, doc="system protection broadcast period")
    estop_flag_bit: int = num(5, ge=0, le=31, doc="status-flag bit of the e-stop (5 newer, 4 older firmware)")
    feedback_sign: Literal["motor", "wheel"] = "motor"
    reconnect_backoff_s: float = num(0.5, gt=0.0)
    connect_timeout_s: float = num(2.0, ge=0.0, doc="wait for feedback from all four nodes at start-up")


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
    baudrate: int = num(500_000, gt=0, doc="UART only (device default 500000); USB ignores it")
    address: int | None = num(None, ge=0, le=255, doc="hedgehog address of the robot")
    max_age_s: float = num(0.5, gt=0.0)
    reconnect_backoff_s: float = num(0.5, gt=0.0)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0)
    read_timeout_s: float = num(0.05, gt=0.0, le=1.0, doc="one blocking read; bounds close() latency")
    stall_limit_s: float = num(0.1, gt=0.0, doc="quiet line: abandon an incomplete frame (0.1 USB)")
    silence_warn_s: float = num(2.0, gt=0.0, doc="connected but no frame this long: one warning")
    latency_compensation: bool = True
    ack_user_frames: bool = False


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
    buffers: int = num(2, ge=1, le=32, doc="V4L2 driver queue length (CAP_PROP_BUFFERSIZE)")
    strict_mode: bool = True
    timestamp: Literal["auto", "grab"] = "auto"
    grab_timeout_s: float = num(2.0, gt=0.0, doc="a grab waiting longer means the camera is gone")
    reconnect_backoff_s: float = num(0.5, gt=0.0)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0)
    replay_speed: float = num(1.0, ge=0.0, doc="0 = as fast as read")
    replay_loop: bool = False


@dataclass(frozen=True)
class PoseConfig:
    heading_source: Literal["beacon", "imu", "odometry"] = "beacon"
    beacon_offset_m: tuple[float, float] = (0.0, 0.0)
    camera_offset_m: tuple[float, float] = (0.0, 0.0)
    map_from_beacon: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_pose_gap_s: float = num(0.25, gt=0.0)
    heading_offset_deg: float = num(0.0, ge=-180.0, le=180.0,
                                    doc="yaw of the heading sensor relative to the robot's forward axis")
    odometry_anchor_window_m: float = num(3.0, gt=0.0, doc="travel over which odometry yaw is aligned")
    odometry_anchor_min_baseline_m: float = num(0.5, gt=0.0, doc="track span needed before anchoring")
    initial_yaw_deg: float | None = num(None, ge=-180.0, le=180.0,
                                        doc="odometry heading: the map yaw at start, until the track anchors it")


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
    input_timeout_s: float = num(0.5, gt=0.0, doc="keyboard: motion stops this long after the last key")
    release_button: int = num(7, ge=0, doc="releases a collision latch (F710/PS4 Start)")
    invert_linear: bool = True
    invert_angular: bool = True
    deadzone: float = num(0.08, ge=0.0, lt=1.0)
    axis_max: int = num(32767, gt=0, doc="evdev: axis full scale when the device cannot be asked")
    evdev_deadman_code: int = num(310, ge=0, doc="BTN_TL")
    evdev_turbo_code: int = num(311, ge=0, doc="BTN_TR")
    evdev_release_code: int = num(315, ge=0, doc="BTN_START")
    evdev_axis_linear_code: int = num(1, ge=0, doc="ABS_Y")
    evdev_axis_angular_code: int = num(0, ge=0, doc="ABS_X")
    reopen_interval_s: float = num(1.0, gt=0.0, doc="retry period after the gamepad is lost")


@dataclass(frozen=True)
class CaptureConfig:
    trigger_distance_m: float = num(0.10, gt=0.0)
    trigger_angle_deg: float = num(10.0, gt=0.0)
    walk: Literal["random", "coverage"] = "random"
    linear_mps: float = num(0.4, gt=0.0)
    angular_radps: float = num(0.8, gt=0.0)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    out_dir: str = "data/capture"
    pose_frame: Literal["base", "camera"] = "base"
    max_pose_age_s: float = num(0.3, gt=0.0, doc="older pose: the robot stops until it returns")
    footprint_radius_m: float = num(0.6, gt=0.0, doc="obstacles are inflated by this + map.inflation_margin_m")
    lookahead_m: float = num(0.3, ge=0.0, doc="free distance kept ahead beyond the stopping distance")
    accel_mps2: float = num(1.0, gt=0.0, doc="for the stopping distance")
    leg_min_m: float = num(0.5, gt=0.0)
    leg_max_m: float = num(3.0, gt=0.0)
    turn_min_deg: float = num(20.0, ge=0.0, le=180.0)
    turn_max_deg: float = num(180.0, gt=0.0, le=180.0)
    backoff_m: float = num(0.3, gt=0.0)
    max_collisions: int = num(3, ge=1, doc="collisions within collision_reset_m of travel that latch")
    collision_reset_m: float = num(2.0, gt=0.0)
    coverage_cell_m: float = num(0.5, gt=0.0)
    coverage_yaw_bins: int = num(8, ge=1)
    seed: int | None = None
    queue_size: int = num(32, ge=1, doc="samples waiting for the disk before frames are dropped")
    fsync: bool = True
    jpeg_quality: int = num(90, ge=1, le=100)
    status_interval_s: float = num(0.5, gt=0.0)

    def __post_init__(self) -> None:
        if self.leg_min_m > self.leg_max_m:
            raise ValueError(f"leg_min_m ({self.leg_min_m}) must be <= leg_max_m ({self.leg_max_m})")
        if self.turn_min_deg > self.turn_max_deg:
            raise ValueError(f"turn_min_deg ({self.turn_min_deg}) must be <= turn_max_deg ({self.turn_max_deg})")


@dataclass(frozen=True)
class LocaliserConfig:
    model: str = "models/model.onnx"
    threads: int = num(0, ge=0, doc="0 = one per core")
    providers: tuple[str, ...] = ("CPUExecutionProvider",)
    graph_optimization: Literal["all", "extended", "basic", "disable"] = "all"
    warmup_runs: int = num(3, ge=0, doc="inferences run at load so the first pose is not slow")


@dataclass(frozen=True)
class FusedConfig:
    """``nav.pose_source: fused``: odometry prediction + localiser measurements with a gate."""

    frames: int = num(1, ge=1, doc="localiser frames per estimate (median; the robot is at rest)")
    localiser_sigma_m: float | None = num(None, gt=0.0, doc="None: from the model's validation metrics")
    localiser_sigma_deg: float | None = num(None, gt=0.0, doc="None: from the model's validation metrics")
    odometry_sigma_per_m: float = num(0.05, ge=0.0, doc="position std growth per metre driven")
    odometry_sigma_deg_per_rad: float = num(3.0, ge=0.0, doc="yaw std growth per radian turned")
    gate_sigma: float = num(3.0, gt=0.0, doc="reject a measurement further than this many std")
    max_rejections: int = num(3, ge=1, doc="this many rejections in a row that agree re-initialise the filter")


@dataclass(frozen=True)
class NavConfig:
    pose_source: Literal["localiser", "beacon", "fused"] = "localiser"
    waypoints: str | None = None
    distance_tolerance_m: float = num(0.5, gt=0.0)
    angle_tolerance_deg: float = num(5.0, gt=0.0)
    step_m: float = num(1.0, gt=0.0)
    linear_mps: float = num(0.3, gt=0.0)
    angular_radps: float = num(0.5, gt=0.0)
    max_pose_age_s: float = num(0.5, gt=0.0)
    watchdog_s: float = num(5.0, gt=0.0, doc="control loop silent this long: latch an e-stop")
    control_hz: float = num(20.0, ge=10.0)
    settle_s: float = num(0.3, ge=0.0, doc="wait after stopping before estimating")
    max_odometry_age_s: float = num(0.2, gt=0.0, doc="capped at base.cmd_timeout_s minus one tick")
    pose_timeout_s: float = num(3.0, gt=0.0, doc="stale pose this long: safety stop")
    waypoint_timeout_s: float = num(300.0, gt=0.0)
    max_iterations: int = num(50, ge=1, doc="outer Algorithm 1 iterations per waypoint")
    max_rotations: int = num(10, ge=1, doc="rotate/re-estimate rounds per iteration before giving up")
    max_blocked_steps: int = num(3, ge=1)
    heading_hold_gain: float = num(0.0, ge=0.0, doc="odometric heading hold while driving (paper: 0)")
    step_clearance_m: float = num(0.4, ge=0.0, doc="half-width of the corridor a step needs free")
    footprint_radius_m: float = num(0.6, ge=0.0, doc="waypoints need this + map.inflation_margin_m free")
    log_dir: str = "runs/nav"
    log_ground_truth: bool = num(True, doc="open the beacon and log it as ground truth")
    ready_timeout_s: float = num(10.0, gt=0.0, doc="devices must answer within this before READY=1")
    fused: FusedConfig = field(default_factory=FusedConfig)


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
