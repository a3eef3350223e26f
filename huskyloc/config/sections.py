"""The service's config sections besides the devices (pose, map, capture, localiser, nav,
contact, view) and :class:`Config`, the whole file."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from huskyloc.config.device_sections import BaseConfig, BeaconConfig, CameraConfig, SimConfig
from huskyloc.config.limits import (
    EVDEV_CODE_MAX,
    HUSKY_MAX_ANGULAR_RADPS,
    HUSKY_MAX_LINEAR_MPS,
    JOYSTICK_INDEX_MAX,
    MAP_EXTENT_M,
    MAX_ACCEL_MPS2,
    MOUNT_OFFSET_MAX_M,
    SEED_MAX,
)
from huskyloc.schema import num

__all__ = [
    "REPO_CONFIG_DIR", "CaptureConfig", "Config", "ContactConfig", "FusedConfig", "LocaliserConfig", "MapConfig",
    "NavConfig", "PoseConfig", "TeleopConfig", "ViewConfig",
]

REPO_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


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
    odometry_sigma_deg_per_m: float = num(1.0, ge=0.0, le=180.0,
                                          doc="yaw std growth per metre driven (a skid-steer base drifts)")
    gate_sigma: float = num(3.0, gt=0.0, le=1000.0, doc="reject a measurement further than this many std")
    max_rejections: int = num(3, ge=1, le=1000, doc="this many rejections in a row that agree re-initialise the filter")
    track_while_moving: bool = True  # localise during a step too (camera frames aligned with odometry)
    track_hz: float = num(10.0, gt=0.0, le=100.0, doc="frames fused per second while moving (at most the camera's)")
    steer_gain: float = num(1.0, ge=0.0, le=20.0, doc="rad/s per rad of heading error to the leg's end while moving")
    moving_sigma_scale: float = num(3.0, ge=1.0, le=100.0,
                                    doc="a frame fused while moving counts as this many localiser sigmas: "
                                        "frames a step apart share most of their error, so each adds little")
    lost_after_rejections: int = num(6, ge=1, le=1000,
                                     doc="position rejections in a row (not agreeing) that mean lost")
    recovery_views: int = num(8, ge=2, le=360, doc="stops of the turn in place when lost")
    recovery_min_votes: int = num(4, ge=1, le=360, doc="views that must agree to re-initialise")
    recovery_radius_m: float = num(0.5, gt=0.0, le=10.0, doc="agreement radius of the consensus")
    recovery_radius_deg: float = num(20.0, gt=0.0, le=180.0, doc="agreement in heading of the consensus")
    recovery_attempts: int = num(2, ge=0, le=100, doc="turns without consensus before a safety stop; 0 = no recovery")

    def __post_init__(self) -> None:
        if self.recovery_min_votes > self.recovery_views:
            raise ValueError(f"recovery_min_votes: must be at most recovery_views ({self.recovery_views}), "
                             f"got {self.recovery_min_votes}")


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
    footprint_length_m: float = num(0.99, gt=0.0, le=10.0, doc="the base's length (A200: 0.99): turns, step ends")
    footprint_width_m: float = num(0.67, gt=0.0, le=10.0, doc="the base's width (A200: 0.67): turns, step ends")
    #: grid: plan each leg on the map (huskyloc.nav.planner); none: the paper's straight legs
    planner: Literal["grid", "none"] = "grid"
    vertex_tolerance_m: float = num(0.3, gt=0.0, le=10.0, doc="T_d at a planned path's intermediate vertices")
    replan_jump_m: float = num(0.5, gt=0.0, le=100.0, doc="an estimate this far from odometry's prediction replans")
    max_replans: int = num(10, ge=0, le=10_000, doc="replans per waypoint before it is given up")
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
class ViewConfig:
    """The live Foxglove view and the MCAP recording of each run (huskyloc.view; docs/view.md)."""

    enabled: bool = num(False, doc="serve the live view (Foxglove WebSocket) on host:port; --view [HOST:]PORT")
    host: str = num("127.0.0.1", doc="address to bind; one that is not loopback is reachable from the network")
    port: int = num(8765, ge=0, le=65535, doc="TCP port; 0: any free one (logged)")
    record: bool = num(True, doc="nav: run.mcap in the report folder; capture: session-N.mcap in the dataset")

    def __post_init__(self) -> None:
        if any(c.isspace() for c in self.host) or "/" in self.host:
            raise ValueError(f"host: expected an address or a host name, got {self.host!r}")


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
    view: ViewConfig = field(default_factory=ViewConfig)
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
