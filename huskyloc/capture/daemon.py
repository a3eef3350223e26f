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
import time
from collections import deque
from typing import Any, TextIO

import structlog

from drivers.contracts import Base, Camera
from drivers.errors import DeviceTimeoutError, EStopLatchedError
from drivers.geometry import Pose2D
from drivers.types import BaseStatus, Frame, Odometry, VelocityCommand
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.capture.coverage import CoverageGrid
from huskyloc.capture.lookback import LookbackHold
from huskyloc.capture.modes import Motion
from huskyloc.capture.sink import SampleSink
from huskyloc.capture.status import Progress, StatusReporter, format_progress
from huskyloc.capture.trigger import MotionTrigger
from huskyloc.capture.types import CaptureLimits, CaptureParams, CaptureStats
from huskyloc.dataset import DatasetWriter, Sample
from huskyloc.errors import SafetyStopError
from huskyloc.metrics import percentile
from huskyloc.reconnect import LinkMonitor
from huskyloc.safety import ContactDetector, MapGuard, PositionSample
from huskyloc.systemd import Notifier
from huskyloc.view.hooks import CaptureView

# CaptureLimits, CaptureParams and CaptureStats live in capture.types; named here for callers
__all__ = ["CaptureDaemon", "CaptureLimits", "CaptureParams", "CaptureSafetyStopError", "CaptureStats"]

log = structlog.get_logger(__name__)

MAX_PENDING_FRAMES = 64
MAX_CAMERA_TIMEOUTS = 5
RATE_WINDOW_S = 10.0
STALE_ODOMETRY_S = 1.0


class CaptureSafetyStopError(SafetyStopError):
    """Capture stopped for safety (e-stop, repeated collisions, the beacon's port lost for
    good). Exit status 3 as every safety stop (:data:`~huskyloc.errors.EXIT_SAFETY_STOP`),
    which the systemd unit lists in ``RestartPreventExitStatus`` so a latched stop is never
    undone by an automatic restart (DESIGN.md §8.3)."""


def _percentile_ms(values: list[float], percent: float) -> float | None:
    """``percent``-th percentile of seconds, in ms (None for none); the convention is :func:`percentile`."""
    return round(1000.0 * percentile(values, percent), 3) if values else None


class CaptureDaemon:
    """``CaptureDaemon(CaptureParams.from_config(config), base=..., camera=..., pose_source=...,
    motion=..., writer=..., clock=..., limits=...).run()``."""

    def __init__(self, params: CaptureParams, *, base: Base, camera: Camera, pose_source: BeaconPoses,
                 motion: Motion, writer: DatasetWriter, clock: Any, limits: CaptureLimits,
                 guard: MapGuard | None = None, coverage: CoverageGrid | None = None,
                 status_stream: TextIO | None = None, notifier: Notifier | None = None,
                 contact: ContactDetector | None = None, view: CaptureView | None = None):
        self.params = params
        self.base = base
        self.camera = camera
        self.pose_source = pose_source
        self.motion = motion
        self.clock = clock
        self.limits = limits
        self.guard = guard
        self.coverage = coverage
        self.notifier = notifier or Notifier(None)
        self.trigger = MotionTrigger(params.trigger_distance_m, params.trigger_angle_deg)
        self.sink = SampleSink(writer, queue_size=params.queue_size)
        self.status = StatusReporter(status_stream, interval_s=params.status_interval_s)
        self.stats = CaptureStats(mode=motion.name, out_dir=str(writer.root), session=writer.session)
        self._pending: deque[Frame] = deque()
        self.contact = contact or ContactDetector(params.contact)
        #: triggered samples waiting out the contact look-back before they go to the writer
        self._held = LookbackHold(params.pose_expiry_s)
        self._was_colliding = False
        self._sample_times: deque[float] = deque()
        self._stop_reason: str | None = None
        self._stale = False
        self._estopped = False
        self._camera_timeouts_in_row = 0
        self._beacon_link = LinkMonitor("beacon", params.beacon_reconnect_grace_s, clock)
        self._start_s = 0.0
        self._last_pose_age_s: float | None = None
        self._odometry: Odometry | None = None
        self._sample_odometry: Odometry | None = None
        #: the recording and live view (huskyloc.view): one call per cycle, one per sample queued
        self.view = view

    # -- control from outside -------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Ask the loop to finish after the current frame (safe from a signal handler: it takes
        no lock, huskyloc/safety/signals.py). Every caller runs in the main thread, the handler
        included; a signal between the test and the store only changes which reason is kept."""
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
        self.pose_source.update(self._odometry if self.params.heading_from_odometry else None)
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
        if self.view is not None:
            self.view.on_cycle(frame, self.pose_source.latest(), self._odometry, now_s, state=self.motion.name)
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
            frame = self.camera.read(self.params.camera_read_timeout_s)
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
        """The wheels say the robot stood still since the last sample (:meth:`MotionTrigger.wheels_still`)."""
        now = self._odometry
        if now is None or self.clock.monotonic() - now.t_mono_s > STALE_ODOMETRY_S:
            return False  # no wheel evidence either way: the pose decides alone
        return self.trigger.wheels_still(self._sample_odometry, now)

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
        if latest is None or age_s > self.params.max_pose_age_s:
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
        command = self.motion.command(latest, now_s, status)
        latched = self.motion.latched_stop()
        if latched is not None:
            self.base.request_estop(latched)
            self._zero_base()
            raise CaptureSafetyStopError(f"{self.motion.label} stopped: {latched} (e-stop latched)")
        if self.guard is not None:
            command = self.guard.limit(latest, command)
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
        fresh_s = self.params.max_pose_age_s
        if latest is not None and now_s - latest.t_mono_s <= fresh_s:
            position = PositionSample(latest.x_m, latest.y_m, latest.t_mono_s)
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
        fix = beacon.latest(self.params.beacon_max_age_s) if beacon is not None and connected else None
        try:
            up = self._beacon_link.observe(connected, {"address": fix.address} if fix is not None else None,
                                           reason="beacon port lost")
        except SafetyStopError as exc:
            self._zero_base()
            raise CaptureSafetyStopError(str(exc)) from exc
        return up

    def _collision_to_back_off(self, status: BaseStatus) -> bool:
        return (self.motion.backs_off_collisions() and self.base.estop_latched
                and self.base.estop_reason == "collision" and not status.estop)

    def _on_estop(self, status: BaseStatus) -> None:
        self._zero_base()
        if not self._estopped:
            self._estopped = True
            log.warning("capture.estop", reported=status.estop, latched=status.estop_latched,
                        reason=self.base.estop_reason)
        # teleop: the operator may release it (the mode reads the release button); the walk ends
        if not self.motion.on_estop(self.pose_source.latest(), self.clock.monotonic(), status):
            reason = self.base.estop_reason or "reported by the base"
            raise CaptureSafetyStopError(f"{self.motion.label} stopped: e-stop ({reason})")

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
                elif now_s - frame.t_mono_s > self.params.pose_expiry_s:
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
        if self.params.pose_frame == "camera":
            pose = base_pose.offset(*self.params.camera_offset_m)
        if not self.trigger.check(pose):
            return
        if self._held.in_contact_window(frame.t_mono_s, now_s):
            self.stats.samples_dropped_contact += 1
            return
        if len(self._held) >= self.params.queue_size:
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
        self._held.add(sample)
        self.trigger.mark(pose)
        self._sample_odometry = self._odometry
        self.stats.trigger_delays_s.append(now_s - frame.t_mono_s)
        if self.coverage is not None:
            self.coverage.add(pose)
        self.stats.samples += 1
        self._sample_times.append(now_s)

    def _release_held(self, before_s: float, *, wait: bool = False) -> None:
        """Held samples taken before ``before_s`` to the writer (at the end: all, waiting);
        new triggers are refused instead when the disk is behind (:meth:`_evaluate`)."""
        submit = self.sink.submit_wait if wait else self.sink.submit
        self._held.release(before_s, self.view.submitting(submit) if self.view is not None else submit)

    def _drop_held(self, since_s: float, until_s: float) -> None:
        """A contact: held samples from ``since_s`` on may show a robot pinned to it, and so
        may frames up to ``until_s`` whose pose is not resolved yet."""
        dropped = self._held.drop(since_s, until_s)
        if dropped:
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
        stats.collisions = self.motion.collisions
        stats.latencies_s = list(self.sink.stats.latencies_s or [])
        stats.write_latency_p50_ms = _percentile_ms(stats.latencies_s, 50.0)
        stats.write_latency_p99_ms = _percentile_ms(stats.latencies_s, 99.0)
        self.status.finish(self._progress(now_s))
        log.info("capture.finished", **stats.as_dict())
