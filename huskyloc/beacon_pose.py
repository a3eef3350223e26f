"""The beacon pose source (DESIGN.md §4): beacon position + a configured heading source, in
the map frame, kept as a time-indexed buffer so a consumer asks for the pose *at* a timestamp.

Frames and offsets (``PoseConfig``):

- ``map_from_beacon = (tx, ty, theta)``: ``p_map = R(theta) p_beacon + (tx, ty)``; a heading
  measured in the beacon frame gains ``theta`` (plus ``heading_offset_deg``, the mounting yaw
  of the paired beacons / IMU relative to the robot's forward axis).
- ``beacon_offset_m``: where the beacon sits in the base frame (x forward, y left), so the base
  centre is ``beacon_map - R(yaw) beacon_offset``. ``camera_offset_m`` likewise for the camera
  (:meth:`drivers.geometry.Pose2D.offset`).

Heading sources (``pose.heading_source``):

- ``beacon``: the paired-beacon heading carried by the fix (``None`` heading = no pose).
- ``imu``: the Marvelmind fused-IMU yaw, interpolated to the fix time.
- ``odometry``: the base's odometry yaw plus an anchor angle, the rotation that best aligns the
  odometry track with the beacon track over the last ``odometry_anchor_window_m`` of travel
  (2-D Procrustes); no pose until the track spans ``odometry_anchor_min_baseline_m``, unless
  ``initial_yaw_deg`` gives the robot's map heading at start (then that anchors it until the
  track takes over: without it a robot that may not move without a pose could never start).

Fixes, IMU yaw and odometry are each a :class:`drivers.timeseries.TimeSeries` (one
interpolation and gap rule for all three); every pose is a stamped
:class:`drivers.geometry.Pose2D` (``t_mono_s`` = the fix's time).

Use: ``poses = BeaconPoses(config.pose, beacon=..., base=...)``; call :meth:`BeaconPoses.update`
once per cycle from the consuming thread (it drains what the beacon's reader thread queued and
polls the base odometry), then read :meth:`BeaconPoses.latest` or
:meth:`BeaconPoses.pose_at` ``(t_mono_s) -> (pose, gap_s) | None`` as often as needed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from collections import deque
from collections.abc import Iterable

import structlog

from drivers.contracts import Base, Beacon
from drivers.geometry import Pose2D, interpolate_angle, interpolate_pose, wrap_angle
from drivers.timeseries import DEFAULT_HISTORY_S, TimeSeries
from drivers.types import BeaconFix, ImuSample, Odometry
from huskyloc.config import PoseConfig

__all__ = ["DEFAULT_HISTORY_S", "BeaconPoses", "OdometryAnchor", "yaw_from_quaternion"]

log = structlog.get_logger(__name__)

#: odometry readings kept for the ``odometry`` heading source (a few seconds at any poll rate)
ODOMETRY_HISTORY_LEN = 512


def yaw_from_quaternion(quaternion_wxyz: tuple[float, float, float, float]) -> float:
    """Rotation about +z of a (w, x, y, z) quaternion (ZYX convention)."""
    w, x, y, z = quaternion_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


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


class BeaconPoses:
    """Beacon fixes + heading source -> stamped map-frame base poses in a time series.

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
        gap_s = config.max_pose_gap_s
        #: the base poses (``None``: an invalid fix, a hole no interpolation spans); a fix is
        #: only ever bracketed, never held: a pose ahead of the newest fix is not known
        self.buffer: TimeSeries[Pose2D] = TimeSeries(interpolate_pose, max_gap_s=gap_s, history_s=history_s)
        # the heading sources' own streams: in order, and read up to one gap past their ends
        self._imu_yaw: TimeSeries[float] = TimeSeries(interpolate_angle, max_gap_s=gap_s, hold_s=gap_s,
                                                      history_s=history_s, ordered=True)
        self._odom: TimeSeries[Pose2D] = TimeSeries(interpolate_pose, max_gap_s=gap_s, hold_s=gap_s,
                                                    history_s=None, max_len=ODOMETRY_HISTORY_LEN, ordered=True)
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
        self._odom.add(odom.t_mono_s, odom.pose)

    # -- output -------------------------------------------------------------------------------
    def pose_at(self, t_mono_s: float) -> tuple[Pose2D, float] | None:
        """Base pose in the map frame at ``t_mono_s`` (stamped with it) and the bracketing
        fixes' spacing."""
        found = self.buffer.at(t_mono_s)
        if found is None or found[0].t_mono_s == t_mono_s:
            return found
        # interpolated: true at the asked time exactly, not at its float re-derivation
        return dataclasses.replace(found[0], t_mono_s=t_mono_s), found[1]

    def latest(self) -> Pose2D | None:
        """The newest valid pose, stamped with its fix's time (its age is the consumer's
        staleness test)."""
        newest = self.buffer.latest_valid()
        return None if newest is None else newest.value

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
        beacon_pose = Pose2D(beacon_xy[0], beacon_xy[1], yaw, fix.t_mono_s)
        return beacon_pose.offset(-bx, -by) if (bx or by) else beacon_pose

    def _heading(self, fix: BeaconFix, beacon_map_xy: tuple[float, float]) -> float | None:
        source = self.config.heading_source
        if source == "beacon":
            if fix.heading_rad is None:
                return None
            return wrap_angle(fix.heading_rad + self._theta + self._heading_offset_rad)
        if source == "imu":
            found = self._imu_yaw.at(fix.t_mono_s)
            return None if found is None else wrap_angle(found[0] + self._theta + self._heading_offset_rad)
        found_odom = self._odom.at(fix.t_mono_s)
        if found_odom is None:
            return None
        odom = found_odom[0]
        bx, by = self.config.beacon_offset_m
        beacon_in_odom = odom.offset(bx, by)
        anchor = self._anchor.add((beacon_in_odom.x_m, beacon_in_odom.y_m), beacon_map_xy)
        if anchor is None and self._initial_anchor_rad is None and self.config.initial_yaw_deg is not None:
            # the robot starts at a known heading: anchor there until the track can do better
            self._initial_anchor_rad = wrap_angle(math.radians(self.config.initial_yaw_deg) - odom.yaw_rad)
        if anchor is None:
            anchor = self._initial_anchor_rad
        return None if anchor is None else wrap_angle(odom.yaw_rad + anchor)
