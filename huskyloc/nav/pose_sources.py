"""Where Algorithm 1's "estimate pose" comes from (``nav.pose_source``).

- ``localiser`` (the paper): one camera frame exposed after the robot came to rest, through
  the CNN (:class:`huskyloc.localiser.Localiser`).
- ``beacon`` (ground truth, for comparison): the newest map-frame pose from the beacon
  (:class:`huskyloc.beacon_pose.BeaconPoses`: position + heading source + mounting offsets),
  as of the cycle's one :meth:`~huskyloc.beacon_pose.BeaconPoses.update` (the navigator's
  position hook, :func:`huskyloc.safety.beacon_position`, runs it every tick).
- ``fused``: a per-axis Kalman filter whose prediction is the wheel odometry since the last
  estimate and whose measurement is the localiser (median of ``nav.fused.frames`` frames), with
  an innovation gate, on position and heading separately: a component further than
  ``gate_sigma`` standard deviations from the prediction is rejected and the prediction kept.
  When the last ``max_rejections`` measurements all had their *position* rejected but agree
  with each other (moved on by odometry), the prediction is what is wrong and the filter
  re-initialises from them; scattered outliers, or a heading the network keeps getting wrong
  at one spot, never do that. The filter adds no motion of its own: it only
  changes what "estimate" returns.

  While the robot drives (``nav.fused.track_while_moving``), :meth:`FusedPoseSource.track` is
  called every control tick: at up to ``track_hz`` it takes the newest camera frame without
  waiting, localises it, moves the measurement on by the odometry between the frame's time and
  now (the odometry at the frame's time is interpolated from the ticks' history), and fuses it
  through the same gate. Frames a step apart see nearly the same view and share most of their
  error, so a frame fused while moving is weighed as ``moving_sigma_scale`` times the
  localiser's σ (it is gated with the plain σ: the gate asks whether one frame is plausible, the
  weight what it adds). Measured in the simulated cabin: weighing them as independent made the
  estimate follow the network's local bias (0.12–0.16 m) while passing a door, into its jamb.

  :meth:`FusedPoseSource.lost_reason` says when the filter cannot be trusted any more:
  ``lost_after_rejections`` position rejections in a row that do not agree with each other, or
  an estimate where the map says the robot cannot be. The navigator then turns in place and
  re-initialises from a consensus of views (:mod:`huskyloc.nav.recovery`).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import structlog

from drivers.clock import Clock
from drivers.contracts import Base, Camera
from drivers.errors import DeviceTimeoutError
from drivers.geometry import Pose2D, angle_diff, interpolate_pose, propagate, relative_motion, wrap_angle
from drivers.timeseries import TimeSeries
from drivers.types import Frame, Odometry
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.config import FusedConfig
from huskyloc.nav.types import PoseEstimate

__all__ = ["BeaconPoseSource", "FrameLocaliser", "FusedPoseSource", "LocaliserPoseSource", "localiser_sigmas"]

log = structlog.get_logger(__name__)

DEFAULT_SIGMA_M = 0.3
DEFAULT_SIGMA_DEG = 8.0
#: frames read at most per estimate while waiting for one exposed after ``not_before_s``
MAX_FRAME_READS = 5
#: odometry history kept for aligning frames taken while moving (a frame older is not fused)
TRACK_HISTORY_S = 2.0
#: two odometry readings further apart than this bracket no frame (ticks are 50 ms apart)
TRACK_MAX_GAP_S = 0.5


class FrameLocaliser(Protocol):
    """What :class:`LocaliserPoseSource` needs of :class:`huskyloc.localiser.Localiser`."""

    def estimate(self, frame: Frame) -> PoseEstimate: ...


class LocaliserPoseSource:
    """The paper's pose source: camera frame -> CNN -> map-frame pose."""

    name = "localiser"

    def __init__(self, camera: Camera, localiser: FrameLocaliser, *, read_timeout_s: float = 1.0):
        self.camera = camera
        self.localiser = localiser
        self.read_timeout_s = read_timeout_s
        self.frames_skipped = 0

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        for _ in range(MAX_FRAME_READS):
            try:
                frame = self.camera.read(self.read_timeout_s)
            except DeviceTimeoutError as exc:
                log.warning("nav.camera_timeout", error=str(exc))
                return None
            if frame.t_mono_s >= not_before_s:
                return self.localiser.estimate(frame)  # stamped with the frame's time
            self.frames_skipped += 1  # exposed while the robot was still moving
        return None

    def poll(self) -> PoseEstimate | None:
        """The newest frame not yet read, localised, without waiting; ``None`` when no new
        frame has come in (the caller is a control loop and must not block on the camera)."""
        try:
            frame = self.camera.read(0.0)
        except DeviceTimeoutError:
            return None
        return self.localiser.estimate(frame)


class BeaconPoseSource:
    """Ground truth as a pose source: the newest valid beacon pose (read only: the cycle's
    owner updates the poses once per tick, see the module doc)."""

    name = "beacon"

    def __init__(self, poses: BeaconPoses):
        self.poses = poses

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        # a fix lags by the beacon latency; its age is judged by the navigator (max_pose_age_s)
        latest = self.poses.latest()
        return None if latest is None else PoseEstimate(latest, self.name)


def localiser_sigmas(config: FusedConfig, metrics: Mapping[str, Any]) -> tuple[float, float]:
    """(sigma_m per axis, sigma_deg) of the localiser: the config's, else derived from the
    model's validation metrics (a 2-D Gaussian error of per-axis sigma has mean distance
    sigma·sqrt(pi/2); a 1-D one has mean absolute value sigma·sqrt(2/pi)), else defaults."""
    sigma_m, sigma_deg = config.localiser_sigma_m, config.localiser_sigma_deg
    position = metrics.get("position_mean_m")
    orientation = metrics.get("orientation_mean_deg")
    if sigma_m is None:
        sigma_m = DEFAULT_SIGMA_M
        if isinstance(position, int | float) and position > 0:
            sigma_m = float(position) / math.sqrt(math.pi / 2)
    if sigma_deg is None:
        sigma_deg = DEFAULT_SIGMA_DEG
        if isinstance(orientation, int | float) and orientation > 0:
            sigma_deg = float(orientation) / math.sqrt(2 / math.pi)
    return sigma_m, sigma_deg


class FusedPoseSource:
    """Odometry prediction + localiser measurement with outlier rejection (see module doc)."""

    name = "fused"

    def __init__(self, localiser_source: LocaliserPoseSource, base: Base, config: FusedConfig,
                 clock: Clock, *, max_odometry_age_s: float = 0.25,
                 sigma_m: float = 0.3, sigma_deg: float = 8.0,
                 is_free: Callable[[float, float], bool] | None = None):
        """``is_free``: whether the robot's centre may stand at (x, y) on the map (None: no
        map check in :meth:`lost_reason`)."""
        self.measure = localiser_source
        self.is_free = is_free
        self.base = base
        self.config = config
        self.sigma_m = sigma_m
        self.sigma_yaw_rad = math.radians(sigma_deg)
        self.clock = clock
        self.max_odometry_age_s = max_odometry_age_s
        self._mean: Pose2D | None = None
        self._var_xy_m2 = 0.0
        self._var_yaw_rad2 = 0.0
        self._odom: Odometry | None = None
        self._rejected: deque[tuple[PoseEstimate, Odometry]] = deque(maxlen=max(1, config.max_rejections))
        self.accepted = 0
        self.rejected = 0
        #: measurements fused while moving (a subset of accepted/rejected)
        self.tracked = 0
        self._position_rejections_in_row = 0
        self._odometry_history: TimeSeries[Pose2D] = TimeSeries(
            interpolate_pose, max_gap_s=TRACK_MAX_GAP_S, hold_s=TRACK_MAX_GAP_S, history_s=TRACK_HISTORY_S,
            ordered=True)
        self._next_track_s = -math.inf

    def estimate(self, not_before_s: float) -> PoseEstimate | None:
        z = self._measurement(not_before_s)
        odom = self.base.odometry_fresh(self.max_odometry_age_s)
        if z is None:
            return None  # the localiser is the sensor: without it there is no fresh pose
        if odom is not None:
            self._odometry_history.add(odom.t_mono_s, odom.pose)
        return self._fuse(z, odom)

    def track(self, odometry: Odometry) -> PoseEstimate | None:
        """While driving (module doc): a frame fused at up to ``track_hz``, else ``None``."""
        self._odometry_history.add(odometry.t_mono_s, odometry.pose)
        if not self.config.track_while_moving or self._mean is None or self._odom is None:
            return None
        if odometry.t_mono_s < self._next_track_s:
            return None
        z = self.measure.poll()
        if z is None:
            return None
        at_frame = self._odometry_history.at(z.t_mono_s)
        if at_frame is None:  # older than the history, or across a gap: nothing to align it with
            log.debug("nav.fused_frame_unaligned", frame_t_s=round(z.t_mono_s, 3))
            return None
        self._next_track_s = odometry.t_mono_s + 1.0 / self.config.track_hz
        moved = propagate(z.pose, relative_motion(at_frame[0], odometry.pose), odometry.t_mono_s)
        self.tracked += 1
        return self._fuse(PoseEstimate(moved, z.source, z.inference_s), odometry, moving=True)

    def lost_reason(self) -> str | None:
        """Why the filter cannot be trusted (module doc), or ``None``."""
        if self._position_rejections_in_row >= self.config.lost_after_rejections:
            return (f"{self._position_rejections_in_row} localiser positions in a row disagreed with odometry "
                    f"and with each other")
        if self._mean is not None and self.is_free is not None and not self.is_free(self._mean.x_m, self._mean.y_m):
            return f"the estimate ({self._mean.x_m:.2f}, {self._mean.y_m:.2f}) m is not in free space"
        return None

    def observe(self, not_before_s: float) -> PoseEstimate | None:
        """One raw measurement at rest (``frames`` frames' median), not fused."""
        return self._measurement(not_before_s)

    def reinitialise(self, estimate: PoseEstimate, odometry: Odometry | None) -> PoseEstimate:
        """Start the filter again from ``estimate`` (after a recovery's consensus)."""
        log.warning("nav.fused_reinitialised", reason="recovery", x_m=round(estimate.x_m, 3),
                    y_m=round(estimate.y_m, 3), yaw_deg=round(math.degrees(estimate.yaw_rad), 1))
        return self._initialise(estimate, odometry)

    def _fuse(self, z: PoseEstimate, odom: Odometry | None, *, moving: bool = False) -> PoseEstimate:
        """Gate and fuse measurement ``z`` (valid at ``odom``'s time) into the filter. A
        rejection while ``moving`` neither counts towards "lost" nor votes for a
        re-initialisation: frames a tenth of a second apart share their error, so they would
        agree with each other about a wrong place."""
        if self._mean is None or odom is None or self._odom is None:
            return self._initialise(z, odom)
        prior = self._predict(odom)
        cfg = self.config
        var_z_m2, var_z_yaw2 = self.sigma_m ** 2, self.sigma_yaw_rad ** 2
        innovation_m = z.pose.distance_to(prior)
        innovation_yaw = abs(angle_diff(z.yaw_rad, prior.yaw_rad))
        # position and heading are gated apart: the network is often right on one, wrong on the other
        position_ok = innovation_m <= cfg.gate_sigma * math.sqrt(self._var_xy_m2 + var_z_m2)
        yaw_ok = innovation_yaw <= cfg.gate_sigma * math.sqrt(self._var_yaw_rad2 + var_z_yaw2)
        x, y, yaw = prior.x_m, prior.y_m, prior.yaw_rad
        if moving:  # weighed as worth less than it looks (module doc); gated as it looks
            var_z_m2 *= cfg.moving_sigma_scale ** 2
            var_z_yaw2 *= cfg.moving_sigma_scale ** 2
        if position_ok:
            k = self._var_xy_m2 / (self._var_xy_m2 + var_z_m2)
            x, y = x + k * (z.x_m - x), y + k * (z.y_m - y)
            self._var_xy_m2 *= 1.0 - k
            self._position_rejections_in_row = 0
        elif not moving:
            self._position_rejections_in_row += 1
        if yaw_ok:
            k = self._var_yaw_rad2 / (self._var_yaw_rad2 + var_z_yaw2)
            yaw = wrap_angle(yaw + k * angle_diff(z.yaw_rad, yaw))
            self._var_yaw_rad2 *= 1.0 - k
        self._mean = mean = Pose2D(x, y, yaw, z.t_mono_s)
        if position_ok and yaw_ok:
            self.accepted += 1
            self._rejected.clear()
            return PoseEstimate(mean, self.name, z.inference_s)
        self.rejected += 1
        if moving:
            log.debug("nav.fused_rejected_moving", innovation_m=round(innovation_m, 3), position_ok=position_ok,
                      innovation_deg=round(math.degrees(innovation_yaw), 1), yaw_ok=yaw_ok)
            return PoseEstimate(mean, self.name, z.inference_s, measurement_accepted=False)
        if position_ok:
            # a heading-only disagreement is no sign of a lost prediction: one view fools the
            # network the same way every time, while odometry yaw drifts slowly (and its
            # growing variance widens the gate until a good heading gets through)
            self._rejected.clear()
        else:
            self._rejected.append((z, odom))
        log.info("nav.fused_rejected", innovation_m=round(innovation_m, 3), position_ok=position_ok,
                 innovation_deg=round(math.degrees(innovation_yaw), 1), yaw_ok=yaw_ok, in_row=len(self._rejected))
        if len(self._rejected) >= cfg.max_rejections:
            agreed = self._consistent_rejections(odom)
            if agreed is not None:
                # the rejected measurements agree with each other, not with the prediction: the
                # prediction is what is wrong (wheel slip, a kidnapped robot); start again from them
                log.warning("nav.fused_reinitialised", rejected_in_row=len(self._rejected))
                return self._initialise(agreed, odom)
        return PoseEstimate(mean, self.name, z.inference_s, measurement_accepted=False)

    def _consistent_rejections(self, odom: Odometry) -> PoseEstimate | None:
        """The mean of the last ``max_rejections`` rejected measurements, each moved on by the
        odometry since it was taken, when they agree within the gate; else None."""
        recent = list(self._rejected)[-self.config.max_rejections:]
        now = odom.pose
        moved = [propagate(z.pose, relative_motion(o.pose, now), odom.t_mono_s) for z, o in recent]
        ref = moved[-1]
        spread_m = max(p.distance_to(ref) for p in moved)
        spread_yaw = max(abs(angle_diff(p.yaw_rad, ref.yaw_rad)) for p in moved)
        gate = self.config.gate_sigma * math.sqrt(2.0)  # the difference of two measurements
        if spread_m > gate * self.sigma_m or spread_yaw > gate * self.sigma_yaw_rad:
            return None
        yaw = wrap_angle(ref.yaw_rad + statistics.fmean(angle_diff(p.yaw_rad, ref.yaw_rad) for p in moved))
        last = recent[-1][0]
        mean = Pose2D(statistics.fmean(p.x_m for p in moved), statistics.fmean(p.y_m for p in moved), yaw,
                      last.t_mono_s)
        return PoseEstimate(mean, last.source, last.inference_s)

    def _measurement(self, not_before_s: float) -> PoseEstimate | None:
        samples = []
        for _ in range(self.config.frames):
            z = self.measure.estimate(not_before_s)
            if z is None:
                return None
            samples.append(z)
        if len(samples) == 1:
            return samples[0]
        # the robot is at rest: the median rejects a single bad frame
        ref = samples[0].yaw_rad
        yaw = wrap_angle(ref + statistics.median(angle_diff(s.yaw_rad, ref) for s in samples))
        median = Pose2D(statistics.median(s.x_m for s in samples), statistics.median(s.y_m for s in samples),
                        yaw, samples[-1].t_mono_s)
        return PoseEstimate(median, "localiser", sum(s.inference_s for s in samples))

    def _initialise(self, z: PoseEstimate, odom: Odometry | None) -> PoseEstimate:
        self._mean = z.pose
        self._var_xy_m2 = self.sigma_m ** 2
        self._var_yaw_rad2 = self.sigma_yaw_rad ** 2
        self._odom = odom
        self._rejected.clear()
        self._position_rejections_in_row = 0
        return PoseEstimate(z.pose, self.name, z.inference_s)

    def _predict(self, odom: Odometry) -> Pose2D:
        assert self._mean is not None and self._odom is not None
        motion = relative_motion(self._odom.pose, odom.pose)
        prior = propagate(self._mean, motion, odom.t_mono_s)
        travelled_m = math.hypot(motion[0], motion[1])
        turned_rad = abs(motion[2])
        cfg = self.config
        self._var_xy_m2 += (cfg.odometry_sigma_per_m * travelled_m) ** 2
        # a heading error turns into a lateral position error over the distance driven
        self._var_xy_m2 += (travelled_m * math.sqrt(self._var_yaw_rad2)) ** 2
        self._var_yaw_rad2 += (math.radians(cfg.odometry_sigma_deg_per_rad) * turned_rad) ** 2
        # a random walk (variance per metre): the same growth whether it is predicted over one
        # step at rest or over the ticks of a step while moving
        self._var_yaw_rad2 += math.radians(cfg.odometry_sigma_deg_per_m) ** 2 * travelled_m
        self._odom = odom
        return prior
