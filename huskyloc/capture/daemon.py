"""The capture daemon: camera frames + pose source -> trigger -> crash-safe dataset, while a
:class:`Motion` (walker or operator) drives the base under the safety rules (DESIGN.md §8).

Per camera frame (the loop's clock is the camera):

1. drain the beacon's packets into the pose source;
2. safety: a contact (:class:`~huskyloc.safety.ContactDetector`: the wheels against the
   command, the beacon's net displacement against the odometry) latches the e-stop as a
   reported collision does; e-stop (reported or latched) and a stale pose (older than
   ``capture.max_pose_age_s``) zero the base; otherwise the mode's command, cut by the
   :class:`MapGuard`, is sent;
3. the frame waits until the pose source has fixes on both sides of its timestamp, then the
   trigger is evaluated on the interpolated pose and the sample is held for the detector's
   ``lookback_s`` (a contact drops the held samples it may have been pinned for), then queued
   for the writer thread;
4. progress, stop conditions (``--samples``, ``--duration`` in clock time, a signal).

Every exit path zeroes the base before the dataset is drained and closed.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, TextIO

import structlog

from drivers.contracts import Base, Camera
from drivers.errors import DeviceTimeoutError, EStopLatchedError
from drivers.types import BaseStatus, Frame, Odometry, VelocityCommand
from huskyloc.capture.coverage import CoverageGrid
from huskyloc.capture.modes import Motion, WalkMotion
from huskyloc.capture.sink import SampleSink
from huskyloc.capture.status import Progress, StatusReporter, format_progress
from huskyloc.capture.trigger import MotionTrigger
from huskyloc.capture.walker import MapGuard
from huskyloc.config import Config
from huskyloc.dataset import DatasetWriter, Sample
from huskyloc.errors import SafetyStopError
from huskyloc.pose import Pose2D, PoseSource, angle_diff
from huskyloc.reconnect import LinkMonitor
from huskyloc.safety import ContactDetector, ContactParams, PositionSample
from huskyloc.systemd import Notifier

__all__ = ["CaptureDaemon", "CaptureLimits", "CaptureSafetyStopError", "CaptureStats"]

log = structlog.get_logger(__name__)

MAX_PENDING_FRAMES = 64
MAX_CAMERA_TIMEOUTS = 5
RATE_WINDOW_S = 10.0
STALE_ODOMETRY_S = 1.0


class CaptureSafetyStopError(SafetyStopError):
    """Capture stopped for safety (e-stop, repeated collisions). Exit status 3, which the
    systemd unit lists in ``RestartPreventExitStatus`` so a latched stop is never undone by
    an automatic restart (DESIGN.md §8.3)."""

    exit_code = 3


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


def _percentile_ms(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))
    return round(1000.0 * ordered[index], 3)


class CaptureDaemon:
    """``CaptureDaemon(config, base, camera, pose_source, motion, writer, ...).run()``."""

    def __init__(self, config: Config, *, base: Base, camera: Camera, pose_source: PoseSource,
                 motion: Motion, writer: DatasetWriter, clock: Any, limits: CaptureLimits,
                 guard: MapGuard | None = None, coverage: CoverageGrid | None = None,
                 status_stream: TextIO | None = None, notifier: Notifier | None = None,
                 contact: ContactDetector | None = None):
        self.config = config
        self.base = base
        self.camera = camera
        self.pose_source = pose_source
        self.motion = motion
        self.clock = clock
        self.limits = limits
        self.guard = guard
        self.coverage = coverage
        self.notifier = notifier or Notifier(None)
        cap = config.capture
        self.trigger = MotionTrigger(cap.trigger_distance_m, cap.trigger_angle_deg)
        self.sink = SampleSink(writer, queue_size=cap.queue_size)
        self.status = StatusReporter(status_stream, interval_s=cap.status_interval_s)
        self.stats = CaptureStats(mode=motion.name, out_dir=str(writer.root), session=writer.session)
        self._pending: deque[Frame] = deque()
        self.contact = contact or ContactDetector(ContactParams.from_config(config.contact))
        #: triggered samples waiting out the contact look-back before they go to the writer
        self._held: deque[Sample] = deque()
        #: (since_s, until_s) of recent contacts: a frame from inside one may show the robot
        #: pinned, even when its pose is resolved (late fixes) after the contact was found
        self._contact_windows: deque[tuple[float, float]] = deque()
        self._was_colliding = False
        self._sample_times: deque[float] = deque()
        self._stop_reason: str | None = None
        self._stop_lock = threading.Lock()
        self._stale = False
        self._estopped = False
        self._camera_timeouts_in_row = 0
        self._expiry_s = config.pose.max_pose_gap_s + config.beacon.max_age_s
        self._beacon_link = LinkMonitor("beacon", config.beacon.reconnect_grace_s, clock)
        self._start_s = 0.0
        self._last_pose_age_s: float | None = None
        self._odometry: Odometry | None = None
        self._sample_odometry: Odometry | None = None

    # -- control from outside -------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Ask the loop to finish after the current frame (safe from a signal handler)."""
        with self._stop_lock:
            if self._stop_reason is None:
                self._stop_reason = reason

    @property
    def stop_reason(self) -> str | None:
        return self._stop_reason

    # -- the loop -----------------------------------------------------------------------------------
    def run(self) -> CaptureStats:
        wall0_s = time.monotonic()  # for the summary only; the loop runs on the injected clock
        self._start_s = self.clock.monotonic()
        log.info("capture.started", mode=self.motion.name, out_dir=self.stats.out_dir,
                 session=self.stats.session, samples=self.limits.samples, duration_s=self.limits.duration_s)
        self.notifier.ready(f"capturing ({self.motion.name})")
        try:
            while self._stop_reason is None:
                self._cycle()
                self.notifier.watchdog()
        finally:
            self._zero_base()
            self._release_held(math.inf, wait=True)
            self.notifier.stopping(f"stopping: {self._stop_reason or 'error'}")
            self.motion.close()
            self.sink.close({"stop_reason": self._stop_reason or "error"})
            self._finish(wall0_s)
        return self.stats

    def _cycle(self) -> None:
        frame = self._read_frame()
        now_s = self.clock.monotonic()
        self._odometry = self._read_odometry()
        self.pose_source.update(self._odometry if self.config.pose.heading_source == "odometry" else None)
        beacon_up = self._check_beacon_link()
        if frame is not None:  # without frames there is no loop rate to keep a command alive
            if beacon_up:
                self._drive(now_s)
            else:
                self._zero_base()
            self.stats.frames += 1
            self._pending.append(frame)
            if len(self._pending) > MAX_PENDING_FRAMES:
                self._pending.popleft()
                self.stats.frames_overflowed += 1
        self._resolve_pending(now_s)
        self._release_held(now_s - self.contact.lookback_s)
        if self.sink.error is not None:
            # the summary says why (``disk_full``: a DiskFullError), then the CLI maps the error
            self.request_stop(str(getattr(self.sink.error, "stop_reason", "write_failed")))
            raise self.sink.error
        self._check_limits(now_s)
        if self.status.due(now_s):
            progress = self._progress(now_s)
            self.status.update(progress, now_s)
            self.notifier.status(format_progress(progress))

    def _read_frame(self) -> Frame | None:
        try:
            frame = self.camera.read(self.config.camera.read_timeout_s)
        except DeviceTimeoutError:
            self.stats.camera_timeouts += 1
            self._camera_timeouts_in_row += 1
            self._zero_base()  # no frames, no loop rate: do not leave a command running
            log.warning("capture.camera_timeout", in_a_row=self._camera_timeouts_in_row)
            if self._camera_timeouts_in_row >= MAX_CAMERA_TIMEOUTS:
                raise
            return None
        self._camera_timeouts_in_row = 0
        return frame

    def _read_odometry(self) -> Odometry | None:
        try:
            return self.base.odometry()
        except Exception:  # a base that cannot report odometry just does not gate triggers
            return None

    def _stationary(self) -> bool:
        """The wheels moved less than half a trigger threshold since the last sample: a trigger
        now is beacon noise on a robot standing still (a teleop pause would fill the dataset
        with copies of one view)."""
        last, now = self._sample_odometry, self._odometry
        if last is None or now is None or self.clock.monotonic() - now.t_mono_s > STALE_ODOMETRY_S:
            return False  # no wheel evidence either way: the pose decides alone
        cap = self.config.capture
        moved_m = math.hypot(now.x_m - last.x_m, now.y_m - last.y_m)
        turned_rad = abs(angle_diff(now.yaw_rad, last.yaw_rad))
        return moved_m < 0.5 * cap.trigger_distance_m and turned_rad < 0.5 * math.radians(cap.trigger_angle_deg)

    # -- safety and motion ------------------------------------------------------------------------
    def _drive(self, now_s: float) -> None:
        status = self._check_contact(now_s, self.base.status())
        if self._collision_to_back_off(status):
            # the one latch the walker may release: a collision it is about to back away from,
            # a bounded number of times (walker.max_collisions); any other e-stop ends the run
            log.warning("capture.collision_release", reason=self.base.estop_reason)
            self.base.release_estop()
            # the latch is the report: the walker must back off even if the flag is down again
            status = dataclasses.replace(status, estop_latched=False, collision=True)
        if status.estop or status.estop_latched or self.base.estop_latched:
            self._on_estop(status)
            return
        self._estopped = False
        latest = self.pose_source.latest()
        age_s = now_s - latest.t_mono_s if latest is not None else math.inf
        self._last_pose_age_s = age_s
        if latest is None or latest.pose is None or age_s > self.config.capture.max_pose_age_s:
            if not self._stale and latest is not None:  # before the first fix it is waiting, not stale
                self.stats.stale_pose_stops += 1
                log.warning("capture.pose_stale", age_s=round(age_s, 3))
            self._stale = True
            self._zero_base()
            return
        if self._stale:
            self._stale = False
            log.info("capture.pose_back" if self.stats.stale_pose_stops else "capture.pose_acquired",
                     age_s=round(age_s, 3))
        command = self.motion.command(latest.pose, now_s, status)
        if isinstance(self.motion, WalkMotion) and self.motion.latched:
            self.base.request_estop("repeated collisions")
            self._zero_base()
            raise CaptureSafetyStopError("random walk stopped: repeated collisions (e-stop latched)")
        if self.guard is not None:
            command = self.guard.limit(latest.pose, command)
        self._send(command)

    def _check_contact(self, now_s: float, status: BaseStatus) -> BaseStatus:
        """Feed the contact detector; a contact latches the e-stop (``collision``) at once, so
        the base stops this cycle, and reads as a reported collision from here on."""
        if status.collision and not self._was_colliding:
            self.contact.reset(now_s)  # the base reported it itself: start afresh after it
            self._drop_held(now_s - self.contact.lookback_s, now_s)
        self._was_colliding = status.collision
        latest = self.pose_source.latest()
        position = None
        fresh_s = self.config.capture.max_pose_age_s
        if latest is not None and latest.pose is not None and now_s - latest.t_mono_s <= fresh_s:
            position = PositionSample(latest.pose.x_m, latest.pose.y_m, latest.t_mono_s)
        event = self.contact.update(now_s, self.base.current_command(), self._odometry, position,
                                    self.base.motor_currents_a())
        if event is None:
            return status
        self.base.request_estop("collision")
        self._drop_held(event.t_s - self.contact.lookback_s, now_s)
        return dataclasses.replace(status, collision=True)

    def _check_beacon_link(self) -> bool:
        """The beacon's port (a USB glitch): lost, the base stops at once and capture waits up to
        ``beacon.reconnect_grace_s`` for it; back as the same hedgehog (address), it goes on;
        else a safety stop (exit 3). A beacon without a port (sim) is always up."""
        beacon = self.pose_source.beacon
        connected = bool(getattr(beacon, "connected", True))
        fix = beacon.latest(self.config.beacon.max_age_s) if beacon is not None and connected else None
        try:
            up = self._beacon_link.observe(connected, {"address": fix.address} if fix is not None else None,
                                           reason="beacon port lost")
        except SafetyStopError as exc:
            self._zero_base()
            raise CaptureSafetyStopError(str(exc)) from exc
        return up

    def _collision_to_back_off(self, status: BaseStatus) -> bool:
        return (isinstance(self.motion, WalkMotion) and not self.motion.latched and self.base.estop_latched
                and self.base.estop_reason == "collision" and not status.estop)

    def _on_estop(self, status: BaseStatus) -> None:
        self._zero_base()
        if not self._estopped:
            self._estopped = True
            log.warning("capture.estop", reported=status.estop, latched=status.estop_latched,
                        reason=self.base.estop_reason)
        if isinstance(self.motion, WalkMotion):
            reason = self.base.estop_reason or "reported by the base"
            raise CaptureSafetyStopError(f"random walk stopped: e-stop ({reason})")
        # teleop: the operator may release it; the mode sees the release button
        latest = self.pose_source.latest()
        if latest is not None and latest.pose is not None:
            self.motion.command(latest.pose, self.clock.monotonic(), status)

    def _send(self, command: VelocityCommand) -> None:
        if command.is_zero:
            self.base.stop()
            return
        try:
            self.base.set_velocity(command.linear_mps, command.angular_radps)
        except EStopLatchedError:
            self._zero_base()  # latched between status() and now: the next cycle handles it

    def _zero_base(self) -> None:
        try:
            self.base.stop()
        except Exception:  # the base's own timeout still zeroes it; keep shutting down
            log.exception("capture.base_stop_failed")

    # -- frames -> samples ------------------------------------------------------------------------
    def _resolve_pending(self, now_s: float) -> None:
        newest_s = self.pose_source.newest_t()
        while self._pending:
            frame = self._pending[0]
            result = self.pose_source.pose_at(frame.t_mono_s)
            if result is None:
                if newest_s is not None and newest_s >= frame.t_mono_s:
                    self.stats.frames_without_pose += 1  # decided: a gap, an invalid fix
                elif now_s - frame.t_mono_s > self._expiry_s:
                    self.stats.frames_expired += 1  # the fixes after it never came
                else:
                    return  # wait for the next fix
                self._pending.popleft()
                continue
            self._pending.popleft()
            self._evaluate(frame, result[0], result[1], now_s)

    def _evaluate(self, frame: Frame, base_pose: Pose2D, gap_s: float, now_s: float) -> None:
        if self.limits.samples is not None and self.stats.samples >= self.limits.samples:
            return
        pose = base_pose
        if self.config.capture.pose_frame == "camera":
            pose = base_pose.offset(*self.config.pose.camera_offset_m)
        if not self.trigger.check(pose):
            return
        if self._in_contact_window(frame.t_mono_s, now_s):
            self.stats.samples_dropped_contact += 1
            return
        if len(self._held) >= self.config.capture.queue_size:
            # the disk is behind: refuse without marking the trigger, so a later frame takes it
            self.stats.triggers_refused += 1
            return
        if self._stationary():
            self.stats.triggers_stationary += 1
            return
        # wall time only labels the row for people; the frame's age is taken on the clock
        t_unix_s = time.time() - max(0.0, now_s - frame.t_mono_s)
        sample = Sample(frame.image_bgr, pose.x_m, pose.y_m, pose.yaw_rad, frame.t_mono_s,
                        pose_gap_s=gap_s, t_unix_s=t_unix_s)
        self._held.append(sample)
        self.trigger.mark(pose)
        self._sample_odometry = self._odometry
        self.stats.trigger_delays_s.append(now_s - frame.t_mono_s)
        if self.coverage is not None:
            self.coverage.add(pose)
        self.stats.samples += 1
        self._sample_times.append(now_s)

    def _release_held(self, before_s: float, *, wait: bool = False) -> None:
        """Submit the held samples taken before ``before_s`` (all of them at the end, waiting
        for the writer). A full queue keeps them held for the next cycle: a sample that has
        waited out its look-back is never dropped for a slow disk (new triggers are refused
        instead, in :meth:`_evaluate`)."""
        while self._held and self._held[0].t_mono_s < before_s:
            sample = self._held[0]
            if not (self.sink.submit_wait(sample) if wait else self.sink.submit(sample)):
                return
            self._held.popleft()

    def _in_contact_window(self, t_mono_s: float, now_s: float) -> bool:
        while self._contact_windows and self._contact_windows[0][1] < now_s - self._expiry_s - 1.0:
            self._contact_windows.popleft()  # no pending frame can be that old any more
        return any(since_s <= t_mono_s <= until_s for since_s, until_s in self._contact_windows)

    def _drop_held(self, since_s: float, until_s: float) -> None:
        """A contact: held samples from ``since_s`` on may show a robot pinned to it, and so
        may frames up to ``until_s`` whose pose is not resolved yet."""
        self._contact_windows.append((since_s, until_s))
        kept = deque(s for s in self._held if s.t_mono_s < since_s)
        dropped = len(self._held) - len(kept)
        if dropped:
            self._held = kept
            self.stats.samples -= dropped
            self.stats.samples_dropped_contact += dropped
            log.info("capture.samples_dropped", reason="contact", samples=dropped)

    # -- progress and the end ---------------------------------------------------------------------
    def _check_limits(self, now_s: float) -> None:
        if self.limits.samples is not None and self.stats.samples >= self.limits.samples:
            self.request_stop("samples")
        elif self.limits.duration_s is not None and now_s - self._start_s >= self.limits.duration_s:
            self.request_stop("duration")

    def _progress(self, now_s: float) -> Progress:
        while self._sample_times and self._sample_times[0] < now_s - RATE_WINDOW_S:
            self._sample_times.popleft()
        window_s = min(RATE_WINDOW_S, max(1e-9, now_s - self._start_s))
        return Progress(samples=self.stats.samples, target=self.limits.samples,
                        rate_sps=len(self._sample_times) / window_s if now_s > self._start_s else 0.0,
                        coverage=self.coverage.coverage() if self.coverage is not None else None,
                        pose_age_s=self._last_pose_age_s, elapsed_s=now_s - self._start_s,
                        state="e-stop" if self._estopped else "pose stale" if self._stale else self.motion.state())

    def _finish(self, wall0_s: float) -> None:
        now_s = self.clock.monotonic()
        stats = self.stats
        stats.stop_reason = self._stop_reason or "error"
        stats.duration_s = round(now_s - self._start_s, 3)
        stats.wall_s = round(time.monotonic() - wall0_s, 3)
        stats.samples = self.sink.stats.written
        stats.contacts = self.contact.contacts
        stats.beacon_outages_s = [round(s, 3) for s in self._beacon_link.outages_s]
        stats.coverage = round(self.coverage.coverage(), 4) if self.coverage is not None else None
        if isinstance(self.motion, WalkMotion):
            stats.collisions = self.motion.walker.collisions
        stats.latencies_s = list(self.sink.stats.latencies_s or [])
        stats.write_latency_p50_ms = _percentile_ms(stats.latencies_s, 0.50)
        stats.write_latency_p99_ms = _percentile_ms(stats.latencies_s, 0.99)
        self.status.finish(self._progress(now_s))
        log.info("capture.finished", **stats.as_dict())
