"""The device sections of the config: ``sim``, ``base`` (with ``base.a200``, ``base.a300``),
``beacon`` and ``camera``. ``huskyloc.devices`` maps them onto each backend's constructor and
settings dataclass by field name (``drivers.registry``). Reconnect back-offs are checked by
:class:`drivers.link.Backoff`, the one place that knows what a working one is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from drivers.link import Backoff
from huskyloc.config.limits import (
    BACKOFF_MAX_S,
    BAUD_MAX,
    HUSKY_MAX_ANGULAR_RADPS,
    HUSKY_MAX_LINEAR_MPS,
    IMAGE_SIDE_MAX,
    MAP_EXTENT_M,
    MAX_ACCEL_MPS2,
    MAX_ANGULAR_ACCEL_RADPS2,
    PLATFORM_MAX_LINEAR_MPS,
    SEED_MAX,
)
from huskyloc.schema import num

__all__ = ["A200Config", "A300Config", "BaseConfig", "BeaconConfig", "CameraConfig", "SimConfig"]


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

    def __post_init__(self) -> None:
        Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_max_s)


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
    backend: Literal["sim", "marvelmind", "replay"] = "sim"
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
    #: replay backend: the dataset whose recorded poses are played back as fixes (docs/marvelmind.md)
    replay_dataset: str | None = None
    replay_speed: float = num(1.0, gt=0.0, le=1000.0, doc="replay: 2 = twice as fast as recorded")
    replay_loop: bool = False

    def __post_init__(self) -> None:
        Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_max_s)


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
        Backoff.from_fields(self.reconnect_backoff_s, self.reconnect_backoff_max_s)
        if self.backend == "v4l2" and (len(self.fourcc) != 4 or not self.fourcc.isascii()):
            raise ValueError(f"fourcc: expected 4 ASCII characters such as MJPG or YUYV, got {self.fourcc!r}")
        if self.sim_follow is not None:
            if not self.sim_follow.strip():
                raise ValueError("sim_follow: empty; give the pose socket path (DIR/pose)")
            if len(self.sim_follow.encode(errors="surrogateescape")) > 107:  # sun_path is 108 bytes
                raise ValueError(f"sim_follow: {self.sim_follow!r} is longer than 107 bytes, too long for a "
                                 "Unix socket path")
            if self.backend != "sim":
                raise ValueError(f"sim_follow: only the sim camera follows a pose link, not {self.backend!r}")
