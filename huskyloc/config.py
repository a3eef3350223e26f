"""Service configuration: one YAML file loaded into frozen, typed dataclasses.

Resolution (DESIGN.md §7): ``--config FILE``; else ``./config/huskyloc.yaml``; else
``/etc/huskyloc/huskyloc.yaml``. ``--set key.path=value`` overrides single keys (the value is
parsed as YAML). Relative paths inside the file are taken relative to the current directory,
except sim world names, which are looked up in the config file's ``worlds/`` folder.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from huskyloc.errors import ConfigError
from huskyloc.schema import build, num

__all__ = [
    "A200Config", "A300Config", "BaseConfig", "BeaconConfig", "CameraConfig", "CaptureConfig",
    "Config", "ContactConfig", "FusedConfig", "LocaliserConfig", "MapConfig", "NavConfig", "PoseConfig", "SimConfig",
    "TeleopConfig", "default_config_path", "load_config", "parse_override", "safe_yaml",
]

REPO_CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
ETC_CONFIG = Path("/etc/huskyloc/huskyloc.yaml")

# Physical ranges shared by several fields. Speeds: the platforms' limits (A200: 1.0 m/s per the
# user manual and husky_base, shared/specs/husky-base.md; A300: 2.0 m/s; both 2.0 rad/s). Field
# bounds take the larger; BaseConfig checks its own backend's limit.
PLATFORM_MAX_LINEAR_MPS = {"sim": 1.0, "a200": 1.0, "a300": 2.0}
HUSKY_MAX_LINEAR_MPS = max(PLATFORM_MAX_LINEAR_MPS.values())
HUSKY_MAX_ANGULAR_RADPS = 2.0
MAX_ACCEL_MPS2 = 10.0  # stopping-distance and ramp settings; the firmware default is 5
MAX_ANGULAR_ACCEL_RADPS2 = 30.0
MAP_EXTENT_M = 1000.0  # an indoor map; any larger coordinate is a unit mistake (mm?)
MOUNT_OFFSET_MAX_M = 2.0  # a sensor on a 1 m robot
SEED_MAX = 2**32 - 1  # numpy's legacy seeding limit
BAUD_MAX = 12_000_000
BACKOFF_MAX_S = 300.0
IMAGE_SIDE_MAX = 8192
JOYSTICK_INDEX_MAX = 255
EVDEV_CODE_MAX = 0x2FF  # KEY_MAX in linux/input-event-codes.h


@dataclass(frozen=True)
class SimConfig:
    world: str = "cabin"
    realtime_factor: float = num(1.0, ge=0.0, le=100.0, doc="0 = as fast as possible")
    seed: int = num(0, ge=0, le=SEED_MAX)
    gl_backend: Literal["auto", "egl", "osmesa"] = "auto"
    beacon_noise_m: float = num(0.02, ge=0.0, le=1.0)
    beacon_rate_hz: float = num(16.0, gt=0.0, le=200.0)
    beacon_latency_s: float = num(0.05, ge=0.0, le=3600.0, doc="large values simulate a beacon that never answers")
    heading_noise_deg: float = num(1.0, ge=0.0, le=180.0)
    odometry_noise: float = num(0.01, ge=0.0, le=1.0, doc="relative wheel-travel noise")
    physics_hz: float = num(100.0, ge=10.0, le=10_000.0)
    max_linear_accel_mps2: float = num(1.0, gt=0.0, le=MAX_ACCEL_MPS2)
    max_angular_accel_radps2: float = num(3.0, gt=0.0, le=MAX_ANGULAR_ACCEL_RADPS2)
    #: blocked robot: the wheels keep turning at the commanded speed (encoders and odometry
    #: report it) while the body stays put, as wheels slipping on the floor do
    wheel_slip: bool = False
    #: (x_m, y_m, yaw_deg) of the robot at start; None: the world file's robot.start
    start: tuple[float, float, float] | None = num(None, ge=(-MAP_EXTENT_M, -MAP_EXTENT_M, -360.0),
                                                   le=(MAP_EXTENT_M, MAP_EXTENT_M, 360.0))


@dataclass(frozen=True)
class A200Config:
    url: str = "/dev/husky"  # anything serial_for_url opens: /dev/..., hwgrep://067b:2303, spy://...
    baudrate: int = num(115200, ge=300, le=BAUD_MAX)
    track_width_m: float = num(0.555, gt=0.0, le=2.0)
    skid_multiplier: float = num(1.875, gt=0.0, le=5.0, doc="effective track = track * multiplier")
    max_speed_mps: float = num(1.0, gt=0.0, le=HUSKY_MAX_LINEAR_MPS, doc="per side; also sent as SET_MAX_SPEED")
    max_accel_mps2: float = num(5.0, gt=0.0, le=MAX_ACCEL_MPS2, doc="ramp sent with every command and as SET_MAX_ACCEL")
    subscription_hz: float = num(50.0, ge=1.0, le=1000.0, doc="encoder stream, rounded to whole Hz")
    safety_hz: int = num(10, ge=1, le=1000, doc="safety flags stream (e-stop latency)")
    status_hz: int = num(1, ge=1, le=1000, doc="system status and power streams")
    ack_timeout_s: float = num(0.2, gt=0.0, le=10.0)
    ack_retries: int = num(3, ge=0, le=100)
    ack_match: Literal["type", "any"] = "type"  # "any": the firmware does not echo the ACKed type
    connect_timeout_s: float = num(5.0, gt=0.0, le=600.0, doc="start-up must succeed within this")
    reconnect_backoff_s: float = num(0.5, gt=0.0, le=BACKOFF_MAX_S)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0, le=BACKOFF_MAX_S)
    silence_timeout_s: float = num(1.0, gt=0.0, le=10.0, doc="no frame this long: disconnected, reopen the port")
    jump_guard_m: float = num(0.165, gt=0.0, le=10.0, doc="larger encoder steps are glitches (plus max-speed travel)")


@dataclass(frozen=True)
class A300Config:
    interface: str = "socketcan"  # any python-can interface name: socketcan, virtual, slcan, pcan, ...
    channel: str = "vcan0"
    bitrate: int = num(1_000_000, ge=10_000, le=8_000_000, doc="passed to adapters that set it; socketcan ignores it")
    wheel_radius_m: float = num(0.1625, gt=0.0, le=1.0)
    track_width_m: float = num(0.562, gt=0.0, le=2.0)
    skid_multiplier: float = num(1.75, gt=0.0, le=5.0, doc="effective track = track * multiplier")
    max_accel_mps2: float = num(4.0, gt=0.0, le=MAX_ACCEL_MPS2, doc="limits speeding up only; stops are immediate")
    feedback_timeout_s: float = num(0.5, gt=0.0, le=10.0, doc="a node silent this long: disconnected, odometry stale")
    protection_period_s: float = num(1.0, gt=0.0, le=60.0, doc="system protection broadcast period")
    estop_flag_bit: int = num(5, ge=0, le=31, doc="status-flag bit of the e-stop (5 newer, 4 older firmware)")
    feedback_sign: Literal["motor", "wheel"] = "motor"
    reconnect_backoff_s: float = num(0.5, gt=0.0, le=BACKOFF_MAX_S)
    connect_timeout_s: float = num(2.0, ge=0.0, le=600.0, doc="wait for feedback from all four nodes at start-up")


@dataclass(frozen=True)
class BaseConfig:
    backend: Literal["sim", "a200", "a300"] = "sim"
    cmd_timeout_s: float = num(0.25, gt=0.0, le=1.0, doc="no new command this long: the driver sends zero")
    command_rate_hz: float = num(20.0, ge=10.0, le=1000.0)
    max_linear_mps: float = num(1.0, gt=0.0, le=HUSKY_MAX_LINEAR_MPS)
    max_angular_radps: float = num(2.0, gt=0.0, le=HUSKY_MAX_ANGULAR_RADPS)
    reconnect_grace_s: float = num(10.0, ge=0.0, le=60.0, doc="link lost mid-route: wait this long, stopped, "
                                   "for it to come back (same device) before a safety stop; 0: stop at once")
    a200: A200Config = field(default_factory=A200Config)
    a300: A300Config = field(default_factory=A300Config)

    def __post_init__(self) -> None:
        limit = PLATFORM_MAX_LINEAR_MPS[self.backend]
        if self.max_linear_mps > limit:
            raise ValueError(f"max_linear_mps: {self.max_linear_mps} m/s is above the {self.backend} "
                             f"platform's limit of {limit} m/s")


@dataclass(frozen=True)
class BeaconConfig:
    backend: Literal["sim", "marvelmind"] = "sim"
    url: str = "/dev/marvelmind"
    baudrate: int = num(500_000, ge=300, le=BAUD_MAX, doc="UART only (device default 500000); USB ignores it")
    address: int | None = num(None, ge=0, le=255, doc="hedgehog address of the robot")
    max_age_s: float = num(0.5, gt=0.0, le=5.0)
    reconnect_backoff_s: float = num(0.5, gt=0.0, le=BACKOFF_MAX_S)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0, le=BACKOFF_MAX_S)
    read_timeout_s: float = num(0.05, gt=0.0, le=1.0, doc="one blocking read; bounds close() latency")
    stall_limit_s: float = num(0.1, gt=0.0, le=10.0, doc="quiet line: abandon an incomplete frame (0.1 USB)")
    silence_warn_s: float = num(2.0, gt=0.0, le=3600.0, doc="connected but no frame this long: one warning")
    reconnect_grace_s: float = num(10.0, ge=0.0, le=60.0, doc="capture: port lost, wait this long, stopped, "
                                   "for it to come back (same hedgehog) before a safety stop; 0: stop at once")
    latency_compensation: bool = True
    ack_user_frames: bool = False


@dataclass(frozen=True)
class CameraConfig:
    backend: Literal["sim", "v4l2", "replay"] = "sim"
    device: str = "/dev/huskyloc-camera"
    width: int = num(640, gt=0, le=IMAGE_SIDE_MAX)
    height: int = num(480, gt=0, le=IMAGE_SIDE_MAX)
    fps: float = num(30.0, gt=0.0, le=1000.0)
    fourcc: str = "MJPG"
    replay_dataset: str | None = None
    read_timeout_s: float = num(1.0, gt=0.0, le=10.0, doc="a frame must arrive within this")
    buffers: int = num(2, ge=1, le=32, doc="V4L2 driver queue length (CAP_PROP_BUFFERSIZE)")
    strict_mode: bool = True
    timestamp: Literal["auto", "grab"] = "auto"
    grab_timeout_s: float = num(2.0, gt=0.0, le=60.0, doc="a grab waiting longer means the camera is gone")
    reconnect_backoff_s: float = num(0.5, gt=0.0, le=BACKOFF_MAX_S)
    reconnect_backoff_max_s: float = num(5.0, gt=0.0, le=BACKOFF_MAX_S)
    replay_speed: float = num(1.0, ge=0.0, le=1000.0, doc="0 = as fast as read")
    replay_loop: bool = False
    #: sim backend: render at the true pose `huskyloc sim devices --link-dir DIR` publishes on
    #: the Unix socket DIR/pose (docs/simulation.md "The mixed setup"); None: this process's world
    sim_follow: str | None = None

    def __post_init__(self) -> None:
        if self.sim_follow is not None:
            if not self.sim_follow.strip():
                raise ValueError("sim_follow: empty; give the pose socket path (DIR/pose)")
            if len(self.sim_follow.encode(errors="surrogateescape")) > 107:  # sun_path is 108 bytes
                raise ValueError(f"sim_follow: {self.sim_follow!r} is longer than 107 bytes, too long for a "
                                 "Unix socket path")
            if self.backend != "sim":
                raise ValueError(f"sim_follow: only the sim camera follows a pose link, not {self.backend!r}")


@dataclass(frozen=True)
class PoseConfig:
    heading_source: Literal["beacon", "imu", "odometry"] = "beacon"
    beacon_offset_m: tuple[float, float] = num((0.0, 0.0), ge=-MOUNT_OFFSET_MAX_M, le=MOUNT_OFFSET_MAX_M,
                                               doc="beacon from the base centre (x forward, y left)")
    camera_offset_m: tuple[float, float] = num((0.0, 0.0), ge=-MOUNT_OFFSET_MAX_M, le=MOUNT_OFFSET_MAX_M,
                                               doc="camera from the base centre (x forward, y left)")
    map_from_beacon: tuple[float, float, float] = num((0.0, 0.0, 0.0),
                                                      ge=(-MAP_EXTENT_M, -MAP_EXTENT_M, -2 * math.pi),
                                                      le=(MAP_EXTENT_M, MAP_EXTENT_M, 2 * math.pi),
                                                      doc="(tx_m, ty_m, theta_rad)")
    max_pose_gap_s: float = num(0.25, gt=0.0, le=2.0, doc="fixes further apart cannot be interpolated to an image time")
    heading_offset_deg: float = num(0.0, ge=-180.0, le=180.0,
                                    doc="yaw of the heading sensor relative to the robot's forward axis")
    odometry_anchor_window_m: float = num(3.0, gt=0.0, le=100.0, doc="travel over which odometry yaw is aligned")
    odometry_anchor_min_baseline_m: float = num(0.5, gt=0.0, le=100.0, doc="track span needed before anchoring")
    initial_yaw_deg: float | None = num(None, ge=-180.0, le=180.0,
                                        doc="odometry heading: the map yaw at start, until the track anchors it")


@dataclass(frozen=True)
class MapConfig:
    path: str | None = None
    inflation_margin_m: float = num(0.10, ge=0.0, le=5.0)


@dataclass(frozen=True)
class TeleopConfig:
    input: Literal["joystick", "evdev", "keyboard"] = "joystick"
    device: str = "/dev/input/js0"
    deadman_button: int = num(4, ge=0, le=JOYSTICK_INDEX_MAX)
    turbo_button: int = num(5, ge=0, le=JOYSTICK_INDEX_MAX)
    axis_linear: int = num(1, ge=0, le=JOYSTICK_INDEX_MAX)
    axis_angular: int = num(0, ge=0, le=JOYSTICK_INDEX_MAX)
    linear_mps: float = num(0.4, gt=0.0, le=HUSKY_MAX_LINEAR_MPS)
    turbo_linear_mps: float = num(1.0, gt=0.0, le=HUSKY_MAX_LINEAR_MPS)
    angular_radps: float = num(0.6, gt=0.0, le=HUSKY_MAX_ANGULAR_RADPS)
    turbo_angular_radps: float = num(1.2, gt=0.0, le=HUSKY_MAX_ANGULAR_RADPS)
    input_timeout_s: float = num(0.5, gt=0.0, le=1.0, doc="keyboard: motion stops this long after the last key")
    release_button: int = num(7, ge=0, le=JOYSTICK_INDEX_MAX, doc="releases a collision latch (F710/PS4 Start)")
    invert_linear: bool = True
    invert_angular: bool = True
    deadzone: float = num(0.08, ge=0.0, lt=1.0)
    axis_max: int = num(32767, gt=0, le=2**31 - 1, doc="evdev: axis full scale when the device cannot be asked")
    evdev_deadman_code: int = num(310, ge=0, le=EVDEV_CODE_MAX, doc="BTN_TL")
    evdev_turbo_code: int = num(311, ge=0, le=EVDEV_CODE_MAX, doc="BTN_TR")
    evdev_release_code: int = num(315, ge=0, le=EVDEV_CODE_MAX, doc="BTN_START")
    evdev_axis_linear_code: int = num(1, ge=0, le=EVDEV_CODE_MAX, doc="ABS_Y")
    evdev_axis_angular_code: int = num(0, ge=0, le=EVDEV_CODE_MAX, doc="ABS_X")
    reopen_interval_s: float = num(1.0, gt=0.0, le=60.0, doc="retry period after the gamepad is lost")


@dataclass(frozen=True)
class CaptureConfig:
    trigger_distance_m: float = num(0.10, gt=0.0, le=10.0)
    trigger_angle_deg: float = num(10.0, gt=0.0, le=180.0)
    walk: Literal["random", "coverage"] = "random"
    linear_mps: float = num(0.4, gt=0.0, le=HUSKY_MAX_LINEAR_MPS)
    angular_radps: float = num(0.8, gt=0.0, le=HUSKY_MAX_ANGULAR_RADPS)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)
    out_dir: str = "data/capture"
    pose_frame: Literal["base", "camera"] = "base"
    max_pose_age_s: float = num(0.3, gt=0.0, le=2.0, doc="older pose: the robot stops until it returns")
    footprint_radius_m: float = num(0.6, gt=0.0, le=5.0, doc="obstacles are inflated by this + map.inflation_margin_m")
    lookahead_m: float = num(0.3, ge=0.0, le=10.0, doc="free distance kept ahead beyond the stopping distance")
    accel_mps2: float = num(1.0, gt=0.0, le=MAX_ACCEL_MPS2, doc="for the stopping distance")
    leg_min_m: float = num(0.5, gt=0.0, le=MAP_EXTENT_M)
    leg_max_m: float = num(3.0, gt=0.0, le=MAP_EXTENT_M)
    turn_min_deg: float = num(20.0, ge=0.0, le=180.0)
    turn_max_deg: float = num(180.0, gt=0.0, le=180.0)
    backoff_m: float = num(0.3, gt=0.0, le=5.0)
    max_collisions: int = num(3, ge=1, le=100, doc="collisions within collision_reset_m (net) that latch")
    collision_reset_m: float = num(2.0, gt=0.0, le=MAP_EXTENT_M)
    coverage_cell_m: float = num(0.5, gt=0.0, le=100.0)
    coverage_yaw_bins: int = num(8, ge=1, le=360)
    seed: int | None = num(None, ge=0, le=SEED_MAX)
    queue_size: int = num(32, ge=1, le=100_000, doc="samples waiting for the disk before frames are dropped")
    fsync: bool = True
    jpeg_quality: int = num(90, ge=1, le=100)
    status_interval_s: float = num(0.5, gt=0.0, le=3600.0)
    min_free_mb: int = num(100, ge=0, le=10_000_000,
                           doc="refuse to start, and stop, with less free disk space (MB) for the dataset")

    def __post_init__(self) -> None:
        if self.leg_min_m > self.leg_max_m:
            raise ValueError(f"leg_min_m ({self.leg_min_m}) must be <= leg_max_m ({self.leg_max_m})")
        if self.turn_min_deg > self.turn_max_deg:
            raise ValueError(f"turn_min_deg ({self.turn_min_deg}) must be <= turn_max_deg ({self.turn_max_deg})")


@dataclass(frozen=True)
class LocaliserConfig:
    model: str = "models/model.onnx"
    threads: int = num(0, ge=0, le=1024, doc="0 = one per core")
    providers: tuple[str, ...] = ("CPUExecutionProvider",)
    graph_optimization: Literal["all", "extended", "basic", "disable"] = "all"
    warmup_runs: int = num(3, ge=0, le=1000, doc="inferences run at load so the first pose is not slow")
    allow_foreign_model: bool = num(False, doc="nav drives on a model whose bounds or training map do not "
                                             "match the map in use (warned instead of refused)")


@dataclass(frozen=True)
class FusedConfig:
    """``nav.pose_source: fused``: odometry prediction + localiser measurements with a gate."""

    frames: int = num(1, ge=1, le=100, doc="localiser frames per estimate (median; the robot is at rest)")
    localiser_sigma_m: float | None = num(None, gt=0.0, le=100.0, doc="None: from the model's validation metrics")
    localiser_sigma_deg: float | None = num(None, gt=0.0, le=180.0, doc="None: from the model's validation metrics")
    odometry_sigma_per_m: float = num(0.05, ge=0.0, le=10.0, doc="position std growth per metre driven")
    odometry_sigma_deg_per_rad: float = num(3.0, ge=0.0, le=180.0, doc="yaw std growth per radian turned")
    gate_sigma: float = num(3.0, gt=0.0, le=1000.0, doc="reject a measurement further than this many std")
    max_rejections: int = num(3, ge=1, le=1000, doc="this many rejections in a row that agree re-initialise the filter")


@dataclass(frozen=True)
class NavConfig:
    pose_source: Literal["localiser", "beacon", "fused"] = "localiser"
    waypoints: str | None = None
    distance_tolerance_m: float = num(0.5, gt=0.0, le=10.0)
    angle_tolerance_deg: float = num(5.0, gt=0.0, le=180.0)
    step_m: float = num(1.0, gt=0.0, le=MAP_EXTENT_M)
    linear_mps: float = num(0.3, gt=0.0, le=HUSKY_MAX_LINEAR_MPS)
    angular_radps: float = num(0.5, gt=0.0, le=HUSKY_MAX_ANGULAR_RADPS)
    max_pose_age_s: float = num(0.5, gt=0.0, le=5.0)
    watchdog_s: float = num(5.0, gt=0.0, le=30.0, doc="control loop silent this long: latch an e-stop")
    control_hz: float = num(20.0, ge=10.0, le=1000.0)
    settle_s: float = num(0.3, ge=0.0, le=60.0, doc="wait after stopping before estimating")
    max_odometry_age_s: float = num(0.2, gt=0.0, le=1.0, doc="capped at base.cmd_timeout_s minus one tick")
    pose_timeout_s: float = num(3.0, gt=0.0, le=30.0, doc="stale pose this long: safety stop")
    waypoint_timeout_s: float = num(300.0, gt=0.0, le=86_400.0)
    max_iterations: int = num(50, ge=1, le=100_000, doc="outer Algorithm 1 iterations per waypoint")
    max_rotations: int = num(10, ge=1, le=10_000, doc="rotate/re-estimate rounds per iteration before giving up")
    max_blocked_steps: int = num(3, ge=1, le=10_000)
    heading_hold_gain: float = num(0.0, ge=0.0, le=100.0, doc="odometric heading hold while driving (paper: 0)")
    step_clearance_m: float = num(0.4, ge=0.0, le=5.0, doc="half-width of the corridor a step needs free")
    footprint_radius_m: float = num(0.6, ge=0.0, le=5.0, doc="waypoints need this + map.inflation_margin_m free")
    log_dir: str = "runs/nav"
    log_ground_truth: bool = num(True, doc="open the beacon and log it as ground truth")
    ready_timeout_s: float = num(10.0, gt=0.0, le=3600.0, doc="devices must answer within this before READY=1")
    fused: FusedConfig = field(default_factory=FusedConfig)


@dataclass(frozen=True)
class ContactConfig:
    """Contact and stall detection (huskyloc.safety.contact; docs/husky-base.md "Contact")."""

    wheel_window_s: float = num(0.3, gt=0.0, le=1.0, doc="measured wheel speed too low this long: contact")
    wheel_ratio: float = num(0.3, gt=0.0, lt=1.0, doc="too low: below this fraction of the command")
    settle_s: float = num(0.5, gt=0.0, le=2.0, doc="a new command gets this long to reach its speed")
    min_linear_mps: float = num(0.1, gt=0.0, le=2.0, doc="slower commands are not judged")
    min_angular_radps: float = num(0.3, gt=0.0, le=4.0, doc="slower turn commands are not judged")
    position_window_s: float = num(0.8, gt=0.0, le=3.0, doc="beacon net displacement over this window")
    position_average_s: float = num(0.2, gt=0.0, le=1.0, doc="fixes averaged at each end of the window")
    position_ratio: float = num(0.5, gt=0.0, lt=1.0, doc="beacon below this fraction of the odometry: contact")
    min_expected_m: float = num(0.2, gt=0.0, le=5.0, doc="position evidence only when odometry expects this much")
    motor_current_a: float | None = num(None, gt=0.0, le=200.0, doc="A200 motor current meaning contact; None: unused")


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
    contact: ContactConfig = field(default_factory=ContactConfig)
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


#: limits on what a config file may make the YAML parser do: a config is a few kB, and a small
#: file of nested aliases ("billion laughs") would otherwise expand to billions of nodes
MAX_CONFIG_BYTES = 1 << 20
MAX_YAML_DEPTH = 32
MAX_YAML_NODES = 100_000


class _YamlRefusedError(Exception):
    """The document is beyond the limits above (raised inside the loader, mapped to ConfigError)."""


class _GuardedLoader(yaml.SafeLoader):
    """``safe_load`` with a nesting limit, an expanded-size limit (aliases count at their full
    size) and duplicate keys refused (otherwise the last one silently wins)."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _YamlRefusedError(f"nested deeper than {MAX_YAML_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        seen: set[str] = set()
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                if key_node.value in seen:
                    line = key_node.start_mark.line + 1
                    raise _YamlRefusedError(f"line {line}: duplicate key {key_node.value!r}")
                seen.add(key_node.value)
        return super().construct_mapping(node, deep)


# PyYAML follows YAML 1.1, where `1e-4` and `1.0e6` are strings (a float needs a dot and a signed
# exponent); take them as numbers, as YAML 1.2 and every user do
_GuardedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _expanded_nodes(node: Any, memo: dict[int, int]) -> int:
    """Nodes the document has once every alias is replaced by what it names."""
    known = memo.get(id(node))
    if known is not None:
        return known
    memo[id(node)] = 1  # a recursive alias counts once here; the limit still stops its growth
    total = 1
    if isinstance(node, yaml.SequenceNode):
        total += sum(_expanded_nodes(child, memo) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        total += sum(_expanded_nodes(k, memo) + _expanded_nodes(v, memo) for k, v in node.value)
    memo[id(node)] = min(total, MAX_YAML_NODES + 1)
    return memo[id(node)]


def safe_yaml(text: str) -> Any:
    """``yaml.safe_load`` within the limits above. Raises ValueError with a one-line reason."""
    if len(text) > MAX_CONFIG_BYTES:
        raise ValueError(f"larger than {MAX_CONFIG_BYTES} bytes; a config is a few kB")
    loader = _GuardedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_nodes(node, {}) > MAX_YAML_NODES:
            raise _YamlRefusedError(f"expands to more than {MAX_YAML_NODES} nodes (aliases of aliases?)")
        return loader.construct_document(node)
    except _YamlRefusedError as exc:
        raise ValueError(str(exc)) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise ValueError(f"invalid YAML: {where}{exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"invalid YAML: {' '.join(str(exc).split())}") from None
    except (TypeError, OverflowError, RecursionError, UnicodeError) as exc:  # e.g. `!!timestamp 2020-13-45`
        raise ValueError(f"invalid YAML value: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"invalid YAML value: {exc}") from None
    finally:
        loader.dispose()


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=3"`` -> (["a", "b"], 3). The value is YAML, so ``true``, ``0.5``, ``[1, 2]``."""
    key, sep, raw = text.partition("=")
    keys = [k.strip() for k in key.split(".")]
    if not sep or not all(keys):
        raise ConfigError("--set", text, "expected key.path=value")
    try:
        value = safe_yaml(raw) if raw.strip() else ""
    except ValueError as exc:
        raise ConfigError("--set", key.strip(), f"value: {exc}") from None
    return keys, value


def _apply(data: dict[str, Any], keys: list[str], value: Any, source: str) -> None:
    node = data
    for i, key in enumerate(keys[:-1]):
        child = node.setdefault(key, {})
        if not isinstance(child, dict):
            raise ConfigError(source, ".".join(keys[: i + 1]), "is not a mapping")
        node = child
    node[keys[-1]] = value


def _read_yaml(path: Path, source: str) -> Any:
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_CONFIG_BYTES + 1)  # never more: /dev/zero is a "file" too
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from exc
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(source, "", f"larger than {MAX_CONFIG_BYTES} bytes; a config is a few kB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                                      "save the file as UTF-8") from None
    try:
        return safe_yaml(text)
    except ValueError as exc:
        raise ConfigError(source, "", str(exc)) from None


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load ``path`` (or the default file; built-in defaults if there is none) and apply
    ``--set`` overrides. Raises :class:`ConfigError` naming the file and key."""
    resolved = Path(path) if path is not None else default_config_path()
    data: dict[str, Any] = {}
    source = "<defaults>"
    if resolved is not None:
        source = str(resolved)
        loaded = _read_yaml(resolved, source)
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
            if exc.key_path == key or exc.key_path.startswith((key + ".", key + "[")):
                raise ConfigError(f"--set {text}", exc.key_path, exc.message) from None
        raise
    return dataclasses.replace(config, source=str(resolved) if resolved is not None else None)
