"""What a capture run is given and what it returns, as values: :class:`CaptureParams` (the
loop's parameters, from the config, as nav takes :class:`~huskyloc.nav.algorithm.NavParams`),
:class:`CaptureLimits` (``--samples``, ``--duration``) and :class:`CaptureStats` (the summary
the CLI prints as YAML).

``CaptureParams.from_config(config)``
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from huskyloc.config import Config
from huskyloc.safety import ContactParams

__all__ = ["CaptureLimits", "CaptureParams", "CaptureStats"]


@dataclass(frozen=True)
class CaptureParams:
    """The capture loop's parameters (each from the config key named beside it)."""

    #: capture.trigger_distance_m / capture.trigger_angle_deg: a sample every 10 cm / 10 degrees
    trigger_distance_m: float
    trigger_angle_deg: float
    #: capture.max_pose_age_s: an older pose stops the robot until it returns
    max_pose_age_s: float
    #: capture.pose_frame: which pose a sample records ("camera": pose.camera_offset_m ahead)
    pose_frame: Literal["base", "camera"]
    camera_offset_m: tuple[float, float]
    #: pose.heading_source is "odometry": the pose source is fed the wheels' odometry
    heading_from_odometry: bool
    #: pose.max_pose_gap_s + beacon.max_age_s: a frame whose next fix has not come by then is given up
    pose_expiry_s: float
    beacon_max_age_s: float
    beacon_reconnect_grace_s: float
    camera_read_timeout_s: float
    #: capture.queue_size: samples waiting for the disk (and held for the contact look-back)
    queue_size: int
    status_interval_s: float
    contact: ContactParams

    @classmethod
    def from_config(cls, config: Config) -> CaptureParams:
        cap = config.capture
        return cls(trigger_distance_m=cap.trigger_distance_m, trigger_angle_deg=cap.trigger_angle_deg,
                   max_pose_age_s=cap.max_pose_age_s, pose_frame=cap.pose_frame,
                   camera_offset_m=config.pose.camera_offset_m,
                   heading_from_odometry=config.pose.heading_source == "odometry",
                   pose_expiry_s=config.pose.max_pose_gap_s + config.beacon.max_age_s,
                   beacon_max_age_s=config.beacon.max_age_s,
                   beacon_reconnect_grace_s=config.beacon.reconnect_grace_s,
                   camera_read_timeout_s=config.camera.read_timeout_s, queue_size=cap.queue_size,
                   status_interval_s=cap.status_interval_s, contact=ContactParams.from_config(config.contact))


@dataclass(frozen=True)
class CaptureLimits:
    samples: int | None = None
    duration_s: float | None = None


@dataclass
class CaptureStats:
    mode: str = ""
    out_dir: str = ""
    session: int = 0
    samples: int = 0
    frames: int = 0
    frames_without_pose: int = 0
    #: no fix after the frame within max_pose_gap_s + beacon.max_age_s (a pose outage)
    frames_expired: int = 0
    #: dropped unevaluated because too many frames waited for a pose (capture fell behind)
    frames_overflowed: int = 0
    triggers_refused: int = 0
    #: triggers on pose noise alone: the wheels say the robot stood still (no sample)
    triggers_stationary: int = 0
    stale_pose_stops: int = 0
    camera_timeouts: int = 0
    collisions: int = 0
    #: beacon ports lost and back within beacon.reconnect_grace_s (clock seconds each)
    beacon_outages_s: list[float] = field(default_factory=list)
    #: contacts the detector found (wheels, beacon net displacement, motor current)
    contacts: int = 0
    #: triggered samples dropped because a contact was found within their look-back
    samples_dropped_contact: int = 0
    coverage: float | None = None
    duration_s: float = 0.0
    wall_s: float = 0.0
    stop_reason: str = ""
    write_latency_p50_ms: float | None = None
    write_latency_p99_ms: float | None = None
    latencies_s: list[float] = field(default_factory=list, repr=False)
    #: clock seconds from a sampled frame's exposure to its trigger (the wait for the next fix)
    trigger_delays_s: list[float] = field(default_factory=list, repr=False)

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data.pop("latencies_s")
        data.pop("trigger_delays_s")
        return data
