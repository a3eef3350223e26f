"""The pose source (DESIGN.md §4): beacon position + a configured heading source, in the map
frame, kept as a time-indexed buffer so a consumer asks for the pose *at* a timestamp.

Frames and offsets (``PoseConfig``):

- ``map_from_beacon = (tx, ty, theta)``: ``p_map = R(theta) p_beacon + (tx, ty)``; a heading
  measured in the beacon frame gains ``theta`` (plus ``heading_offset_deg``, the mounting yaw
  of the paired beacons / IMU relative to the robot's forward axis).
- ``beacon_offset_m``: where the beacon sits in the base frame (x forward, y left), so the base
  centre is ``beacon_map - R(yaw) beacon_offset``. ``camera_offset_m`` likewise for the camera
  (:meth:`Pose2D.offset`).

Heading sources (``pose.heading_source``):

- ``beacon``: the paired-beacon heading carried by the fix (``None`` heading = no pose).
- ``imu``: the Marvelmind fused-IMU yaw, interpolated to the fix time.
- ``odometry``: the base's odometry yaw plus an anchor angle, the rotation that best aligns the
  odometry track with the beacon track over the last ``odometry_anchor_window_m`` of travel
  (2-D Procrustes); no pose until the track spans ``odometry_anchor_min_baseline_m``, unless
  ``initial_yaw_deg`` gives the robot's map heading at start (then that anchors it until the
  track takes over: without it a robot that may not move without a pose could never start).

Use: ``source = PoseSource(config.pose, beacon=..., base=...)``; call :meth:`PoseSource.update`
from the consuming thread (it drains what the beacon's reader thread queued and polls the base
odometry), then :meth:`PoseSource.pose_at` ``(t_mono_s) -> (pose, gap_s) | None``.
"""

from __future__ import annotations

import bisect
import contextlib
import math
import threading
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import structlog

from drivers.contracts import Base, Beacon
from drivers.types import BeaconFix, ImuSample, Odometry
from huskyloc.config import PoseConfig

__all__ = [
    "OdometryAnchor",
    "Pose2D",
    "PoseBuffer",
    "PoseFix",
    "PoseSource",
    "TimedAngles",
    "angle_diff",
    "interpolate_angle",
    "wrap_angle",
    "yaw_from_quaternion",
]

log = structlog.get_logger(__name__)

#: how much history the buffers keep; a consumer asking further back gets None
DEFAULT_HISTORY_S = 10.0


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi]."""
    wrapped = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


def angle_diff(a_rad: float, b_rad: float) -> float:
    """The signed shortest rotation from ``b`` to ``a``, in (-pi, pi]."""
    return wrap_angle(a_rad - b_rad)


def interpolate_angle(a_rad: float, b_rad: float, fraction: float) -> float:
    """Interpolate on the circle, along the shorter arc from ``a`` to ``b``."""
    return wrap_angle(a_rad + fraction * angle_diff(b_rad, a_rad))


def yaw_from_quaternion(quaternion_wxyz: tuple[float, float, float, float]) -> float:
    """Rotation about +z of a (w, x, y, z) quaternion (ZYX convention)."""
    w, x, y, z = quaternion_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose in the map frame; ``yaw_rad`` counter-clockwise from +x, in (-pi, pi]."""

    x_m: float
    y_m: float
    yaw_rad: float

    def offset(self, forward_m: float, left_m: float) -> Pose2D:
        """The pose of a point mounted at (forward, left) in this pose's body frame."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return Pose2D(self.x_m + c * forward_m - s * left_m, self.y_m + s * forward_m + c * left_m,
                      self.yaw_rad)

    def distance_to(self, other: Pose2D) -> float:
        return math.hypot(self.x_m - other.x_m, self.y_m - other.y_m)

    def turn_to(self, other: Pose2D) -> float:
        """Absolute yaw difference to ``other``, radians in [0, pi]."""
        return abs(angle_diff(other.yaw_rad, self.yaw_rad))


@dataclass(frozen=True, slots=True)
class PoseFix:
    """One map-frame pose at ``t_mono_s``; ``valid=False`` marks a hole (invalid fix)."""

    t_mono_s: float
    pose: Pose2D | None

    @property
    def valid(self) -> bool:
        return self.pose is not None


class PoseBuffer:
    """Time-indexed poses with interpolation. Not thread-safe (the source serialises)."""

    def __init__(self, max_pose_gap_s: float, history_s: float = DEFAULT_HISTORY_S):
        if max_pose_gap_s <= 0:
            raise ValueError(f"max_pose_gap_s must be > 0, got {max_pose_gap_s}")
        self.max_pose_gap_s = max_pose_gap_s
        self.history_s = history_s
        self._times: list[float] = []
        self._fixes: list[PoseFix] = []

    def __len__(self) -> int:
        return len(self._fixes)

    def add(self, t_mono_s: float, pose: Pose2D | None) -> None:
        """Insert a pose (``None``: an invalid fix, which no interpolation may span)."""
        index = bisect.bisect_right(self._times, t_mono_s)
        if index > 0 and self._times[index - 1] == t_mono_s:
            self._fixes[index - 1] = PoseFix(t_mono_s, pose)  # a re-delivered fix replaces
            return
        self._times.insert(index, t_mono_s)
        self._fixes.insert(index, PoseFix(t_mono_s, pose))
        horizon_s = self._times[-1] - self.history_s
        drop = bisect.bisect_left(self._times, horizon_s)
        if drop:
            del self._times[:drop]
            del self._fixes[:drop]

    def newest(self) -> PoseFix | None:
        """The newest entry, valid or not."""
        return self._fixes[-1] if self._fixes else None

    def latest_valid(self) -> PoseFix | None:
        for fix in reversed(self._fixes):
            if fix.valid:
                return fix
        return None

    def pose_at(self, t_mono_s: float) -> tuple[Pose2D, float] | None:
        """The pose at ``t_mono_s`` and the spacing of the bracketing fixes (``gap_s``).

        ``None`` when ``t`` is not bracketed by two valid fixes (outside the buffer, or not yet
        seen), when they are further apart than ``max_pose_gap_s``, or when either is invalid.
        """
        index = bisect.bisect_left(self._times, t_mono_s)
        if index < len(self._times) and self._times[index] == t_mono_s:
            exact = self._fixes[index]
            return (exact.pose, 0.0) if exact.pose is not None else None
        if index == 0 or index == len(self._times):
            return None
        before, after = self._fixes[index - 1], self._fixes[index]
        if before.pose is None or after.pose is None:
            return None
        gap_s = after.t_mono_s - before.t_mono_s
        if gap_s > self.max_pose_gap_s:
            return None
        fraction = (t_mono_s - before.t_mono_s) / gap_s
        a, b = before.pose, after.pose
        pose = Pose2D(a.x_m + fraction * (b.x_m - a.x_m), a.y_m + fraction * (b.y_m - a.y_m),
                      interpolate_angle(a.yaw_rad, b.yaw_rad, fraction))
        return pose, gap_s


class TimedAngles:
    """A short history of (t, angle) readings, interpolated on the circle."""

    def __init__(self, max_gap_s: float, history_s: float = DEFAULT_HISTORY_S):
        self.max_gap_s = max_gap_s
        self.history_s = history_s
        self._times: deque[float] = deque()
        self._angles: deque[float] = deque()

    def add(self, t_mono_s: float, angle_rad: float) -> None:
        if self._times and t_mono_s <= self._times[-1]:
            return  # out of order or repeated: the history stays sorted
        self._times.append(t_mono_s)
        self._angles.append(angle_rad)
        while self._times and self._times[0] < t_mono_s - self.history_s:
            self._times.popleft()
            self._angles.popleft()

    def at(self, t_mono_s: float) -> float | None:
        """Interpolated angle; the nearest reading within ``max_gap_s`` outside the span."""
        times = self._times
        if not times:
            return None
        index = bisect.bisect_left(times, t_mono_s)
        if index == len(times):
            return self._angles[-1] if t_mono_s - times[-1] <= self.max_gap_s else None
        if times[index] == t_mono_s:
            return self._angles[index]
        if index == 0:
            return self._angles[0] if times[0] - t_mono_s <= self.max_gap_s else None
        t0, t1 = times[index - 1], times[index]
        if t1 - t0 > self.max_gap_s:
            return None
        return interpolate_angle(self._angles[index - 1], self._angles[index], (t_mono_s - t0) / (t1 - t0))


class OdometryAnchor:
    """The angle that rotates the odometry frame onto the map frame, from paired positions.

    Each pair is (beacon position predicted from odometry, in the odom frame; beacon position
    measured, in the map frame). The best rotation over a window of recent travel is the 2-D
    Procrustes solution ``atan2(sum(o x m), sum(o . m))`` on centred points.
    """

    def __init__(self, window_m: float, min_baseline_m: float):
        self.window_m = window_m
        self.min_baseline_m = min_baseline_m
        self._pairs: deque[tuple[float, float, float, float]] = deque()
        self._travel_m: deque[float] = deque()
        self.angle_rad: float | None = None

    def add(self, odom_xy: tuple[float, float], map_xy: tuple[float, float]) -> float | None:
        if self._pairs:
            last = self._pairs[-1]
            step_m = math.hypot(odom_xy[0] - last[0], odom_xy[1] - last[1])
            if step_m < 0.01:
                return self.angle_rad  # standing still adds no information, only weight
            self._travel_m.append(self._travel_m[-1] + step_m)
        else:
            self._travel_m.append(0.0)
        self._pairs.append((odom_xy[0], odom_xy[1], map_xy[0], map_xy[1]))
        while self._travel_m[-1] - self._travel_m[0] > self.window_m and len(self._pairs) > 2:
            self._pairs.popleft()
            self._travel_m.popleft()
        self._solve()
        return self.angle_rad

    def _solve(self) -> None:
        n = len(self._pairs)
        if n < 3:
            return
        ox = sum(p[0] for p in self._pairs) / n
        oy = sum(p[1] for p in self._pairs) / n
        mx = sum(p[2] for p in self._pairs) / n
        my = sum(p[3] for p in self._pairs) / n
        cross = dot = spread = 0.0
        for px, py, qx, qy in self._pairs:
            ax, ay, bx, by = px - ox, py - oy, qx - mx, qy - my
            cross += ax * by - ay * bx
            dot += ax * bx + ay * by
            spread = max(spread, math.hypot(ax, ay))
        if 2.0 * spread < self.min_baseline_m:
            return  # keep the last good anchor: a short track gives a noisy angle
        first = self.angle_rad is None
        self.angle_rad = math.atan2(cross, dot)
        if first:
            log.info("pose.odometry_anchored", angle_deg=round(math.degrees(self.angle_rad), 2))


@dataclass(frozen=True, slots=True)
class _OdomSample:
    t_mono_s: float
    x_m: float
    y_m: float
    yaw_rad: float


class PoseSource:
    """Beacon fixes + heading source -> map-frame base poses in a :class:`PoseBuffer`.

    Thread model: the beacon's reader thread only queues packets (:meth:`on_packet`, a beacon
    listener); :meth:`update` on the consumer's thread does the work. Odometry (for the
    ``odometry`` heading source) is polled from ``base`` on every :meth:`update`.
    """

    def __init__(self, config: PoseConfig, *, beacon: Beacon | None = None, base: Base | None = None,
                 address: int | None = None, history_s: float = DEFAULT_HISTORY_S):
        self.config = config
        self.base = base
        self.beacon = beacon
        self.address = address if address is not None else (beacon.address if beacon else None)
        self.buffer = PoseBuffer(config.max_pose_gap_s, history_s)
        self._imu_yaw = TimedAngles(config.max_pose_gap_s, history_s)
        self._odom: deque[_OdomSample] = deque(maxlen=512)
        self._anchor = OdometryAnchor(config.odometry_anchor_window_m, config.odometry_anchor_min_baseline_m)
        self._queue: deque[BeaconFix | ImuSample] = deque(maxlen=4096)
        self._lock = threading.Lock()
        tx, ty, theta = config.map_from_beacon
        self._cos, self._sin, self._theta = math.cos(theta), math.sin(theta), theta
        self._tx, self._ty = tx, ty
        self._heading_offset_rad = math.radians(config.heading_offset_deg)
        self._initial_anchor_rad: float | None = None
        self.fixes_used = 0
        self.fixes_rejected = 0
        if config.heading_source == "odometry" and base is None:
            raise ValueError("pose.heading_source 'odometry' needs a base")
        if beacon is not None:
            beacon.add_listener(self.on_packet)

    def close(self) -> None:
        """Detach from the beacon."""
        if self.beacon is not None:
            with contextlib.suppress(ValueError):  # already removed
                self.beacon.remove_listener(self.on_packet)
            self.beacon = None

    # -- input --------------------------------------------------------------------------------
    def on_packet(self, packet: BeaconFix | ImuSample) -> None:
        """Beacon listener: queue for :meth:`update` (called on the reader thread)."""
        if self.address is not None and packet.address != self.address:
            return
        with self._lock:
            self._queue.append(packet)

    def update(self, odometry: Odometry | None = None) -> int:
        """Process queued packets (and an odometry reading); returns fixes added."""
        if self.config.heading_source == "odometry":
            if odometry is None and self.base is not None:
                odometry = self.base.odometry()
            if odometry is not None:
                self.add_odometry(odometry)
        with self._lock:
            packets = list(self._queue)
            self._queue.clear()
        return self.feed(packets)

    def feed(self, packets: Iterable[BeaconFix | ImuSample]) -> int:
        """Process packets directly (replays and tests); returns fixes added."""
        imu = [p for p in packets if isinstance(p, ImuSample)]
        fixes = [p for p in packets if isinstance(p, BeaconFix)]
        for sample in imu:  # IMU first: its yaw brackets fixes that arrived in the same batch
            self._add_imu(sample)
        for fix in fixes:
            self._add_fix(fix)
        return len(fixes)

    def add_odometry(self, odom: Odometry) -> None:
        if self._odom and odom.t_mono_s <= self._odom[-1].t_mono_s:
            return
        self._odom.append(_OdomSample(odom.t_mono_s, odom.x_m, odom.y_m, odom.yaw_rad))

    # -- output -------------------------------------------------------------------------------
    def pose_at(self, t_mono_s: float) -> tuple[Pose2D, float] | None:
        """Base pose in the map frame at ``t_mono_s`` and the bracketing fixes' spacing."""
        return self.buffer.pose_at(t_mono_s)

    def latest(self) -> PoseFix | None:
        """The newest valid pose (its age is the consumer's staleness test)."""
        return self.buffer.latest_valid()

    def newest_t(self) -> float | None:
        """Time of the newest fix, valid or not: frames older than it are decided."""
        newest = self.buffer.newest()
        return newest.t_mono_s if newest else None

    # -- internals ----------------------------------------------------------------------------
    def _to_map(self, x_m: float, y_m: float) -> tuple[float, float]:
        return (self._cos * x_m - self._sin * y_m + self._tx, self._sin * x_m + self._cos * y_m + self._ty)

    def _add_imu(self, sample: ImuSample) -> None:
        yaw = sample.yaw_rad if sample.yaw_rad is not None else yaw_from_quaternion(sample.quaternion_wxyz)
        self._imu_yaw.add(sample.t_mono_s, yaw)

    def _add_fix(self, fix: BeaconFix) -> None:
        pose = self._pose_of(fix) if fix.valid else None
        if pose is None:
            self.fixes_rejected += 1
        else:
            self.fixes_used += 1
        self.buffer.add(fix.t_mono_s, pose)

    def _pose_of(self, fix: BeaconFix) -> Pose2D | None:
        beacon_xy = self._to_map(fix.x_m, fix.y_m)
        yaw = self._heading(fix, beacon_xy)
        if yaw is None:
            return None
        bx, by = self.config.beacon_offset_m
        beacon_pose = Pose2D(beacon_xy[0], beacon_xy[1], yaw)
        return beacon_pose.offset(-bx, -by) if (bx or by) else beacon_pose

    def _heading(self, fix: BeaconFix, beacon_map_xy: tuple[float, float]) -> float | None:
        source = self.config.heading_source
        if source == "beacon":
            if fix.heading_rad is None:
                return None
            return wrap_angle(fix.heading_rad + self._theta + self._heading_offset_rad)
        if source == "imu":
            yaw = self._imu_yaw.at(fix.t_mono_s)
            return None if yaw is None else wrap_angle(yaw + self._theta + self._heading_offset_rad)
        odom = self._odom_at(fix.t_mono_s)
        if odom is None:
            return None
        bx, by = self.config.beacon_offset_m
        c, s = math.cos(odom.yaw_rad), math.sin(odom.yaw_rad)
        beacon_in_odom = (odom.x_m + c * bx - s * by, odom.y_m + s * bx + c * by)
        anchor = self._anchor.add(beacon_in_odom, beacon_map_xy)
        if anchor is None and self._initial_anchor_rad is None and self.config.initial_yaw_deg is not None:
            # the robot starts at a known heading: anchor there until the track can do better
            self._initial_anchor_rad = wrap_angle(math.radians(self.config.initial_yaw_deg) - odom.yaw_rad)
        if anchor is None:
            anchor = self._initial_anchor_rad
        return None if anchor is None else wrap_angle(odom.yaw_rad + anchor)

    def _odom_at(self, t_mono_s: float) -> _OdomSample | None:
        samples = self._odom
        if not samples:
            return None
        times = [o.t_mono_s for o in samples]
        index = bisect.bisect_left(times, t_mono_s)
        limit_s = self.config.max_pose_gap_s
        if index == len(samples):
            last = samples[-1]
            return last if t_mono_s - last.t_mono_s <= limit_s else None
        if index == 0 or times[index] == t_mono_s:
            first = samples[index]
            return first if first.t_mono_s - t_mono_s <= limit_s else None
        a, b = samples[index - 1], samples[index]
        if b.t_mono_s - a.t_mono_s > limit_s:
            return None
        f = (t_mono_s - a.t_mono_s) / (b.t_mono_s - a.t_mono_s)
        return _OdomSample(t_mono_s, a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m),
                           interpolate_angle(a.yaw_rad, b.yaw_rad, f))
