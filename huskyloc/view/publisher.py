"""The one object the daemons call to be seen: a Foxglove WebSocket server (live view) and an
MCAP recording, fed by the same calls (the Foxglove SDK logs every message to every sink of
the publisher's own :class:`foxglove.Context`).

Never blocks the control loop. Every public method only checks a rate limit and puts a tuple
on a bounded queue; one publisher thread (:mod:`huskyloc.view.worker`) builds the messages
(JPEG encoding included), logs them to the SDK, closes an MCAP chunk every ``flush_interval_s``
and keeps the driven paths.
A full queue drops the new message and counts it (``stats``). Slow WebSocket clients are the
SDK's business: each has a backlog of ``client_backlog`` messages, the oldest data message
is dropped when it fills (``message_backlog_size``), so memory stays bounded.

Topics (:mod:`huskyloc.view.topics`; schemas are Foxglove's own, see :mod:`huskyloc.view.messages`)::

    /camera/image     foxglove.CompressedImage   JPEG, at most camera_max_hz
    /map              foxglove.Grid              frame map, once and on change
    /map/inflated     foxglove.Grid              the map the planner and step checks use
    /pose/estimate    foxglove.PoseInFrame       the pose source's estimates (map), one per "estimate pose"
    /pose/belief      foxglove.PoseInFrame       nav: the navigator's belief per tick (estimate + odometry)
    /pose/truth       foxglove.PoseInFrame       beacon / sim ground truth (map)
    /pose/odometry    foxglove.PoseInFrame       wheel odometry (frame odom)
    /tf               foxglove.FrameTransform    map→base_link (primary pose), base_link→camera
    /scene/route      foxglove.SceneUpdate       waypoints and the legs between them
    /scene/plan       foxglove.SceneUpdate       the planned path
    /scene/driven     foxglove.SceneUpdate       driven paths, true and believed (new segments)
    /scene/samples    foxglove.SceneUpdate       captured sample positions (new batches)
    /status           JSON (huskyloc.Status)     state, waypoint, distance, inference, beacon age, base
    /log              foxglove.Log               every structlog event (huskyloc.view.logs)

Times: callers pass ``t_mono_s`` on the daemon's clock (``clock``: ``time.monotonic`` on the
robot, the simulator's clock in a sim run, DESIGN.md §4); messages carry epoch nanoseconds,
``t_mono_s`` plus the wall−clock offset taken when the publisher opened (recorded as MCAP
metadata ``huskyloc.clock``: ``wall_minus_mono_ns``). The rate of flushes and scene segments
is kept on the real monotonic clock.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog
from foxglove.websocket import ChannelView, Client, ServerListener

from huskyloc.errors import HuskylocError
from huskyloc.occupancy import OccupancyMap
from huskyloc.view.settings import ViewSettings, is_loopback_host
from huskyloc.view.topics import PATHS, POSE_KINDS, TOPICS
from huskyloc.view.worker import STOP, PublisherWorker

__all__ = ["MAX_FRAMES_IN_FLIGHT", "PATHS", "POSE_KINDS", "TOPICS", "ViewPublisher"]

log = structlog.get_logger(__name__)

#: camera frames waiting in the queue at most (each holds a full image)
MAX_FRAMES_IN_FLIGHT = 2


class _SubscribeListener(ServerListener):
    """WebSocket server listener: a new subscription asks for the latched messages again
    (map, route, static transform): the live protocol has no latching of its own."""

    def __init__(self, wanted: threading.Event):
        self._wanted = wanted

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._wanted.set()


class ViewPublisher:
    """``ViewPublisher(settings, mcap_path=run_dir / "run.mcap", verb="nav")``; then one call per
    tick/sample from the daemon (``pose``, ``camera``, ``status``, ...) and ``close()``.

    With neither the server enabled nor a recording path it is inert (no thread, every call
    returns at once): :meth:`disabled` is that publisher.
    """

    def __init__(self, settings: ViewSettings, *, mcap_path: Path | None = None, verb: str = "huskyloc",
                 primary_pose: str = "estimate", camera_mount: tuple[float, float, float, float] = (0, 0, 0, 0),
                 overwrite: bool = False, blocking: bool = False, wall_minus_mono_ns: int | None = None,
                 clock: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] = time.time):
        if primary_pose not in POSE_KINDS:
            raise ValueError(f"primary_pose: expected one of {POSE_KINDS}, got {primary_pose!r}")
        self.settings = settings
        self.verb = verb
        self.primary_pose = primary_pose
        self.camera_mount = camera_mount
        self.mcap_path = mcap_path if settings.record else None
        self.active = settings.enabled or self.mcap_path is not None
        self.port: int | None = None
        self.stats: dict[str, int] = {"queued": 0, "dropped_queue_full": 0, "dropped_frames_in_flight": 0,
                                      "skipped_camera_rate": 0, "published": 0, "errors": 0, "flushes": 0}
        self._clock = clock
        self.wall_minus_mono_ns = (round(wall_clock() * 1e9) - round(clock() * 1e9)
                                   if wall_minus_mono_ns is None else wall_minus_mono_ns)
        # an offline export (not a daemon) may wait for room in the queue instead of dropping
        self._blocking = blocking
        self._queue: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=settings.queue_size)
        self._frames_in_flight = 0
        self._frames_lock = threading.Lock()
        self._last_camera_s = -math.inf
        self._closed = False
        self._thread: threading.Thread | None = None
        self._republish = threading.Event()
        self._writer: Any = None
        self._server: Any = None
        self._overwrite = overwrite
        if self.active:
            self._open()

    @classmethod
    def disabled(cls) -> ViewPublisher:
        return cls(ViewSettings(enabled=False, record=False))

    # -- set-up --------------------------------------------------------------------------------
    def _open(self) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._context = foxglove.Context()
        ctx = self._context
        if self.mcap_path is not None:
            self.mcap_path.parent.mkdir(parents=True, exist_ok=True)
            # LZ4: cheap on the robot's CPU; a flush closes the chunk so a SIGKILL loses at most
            # flush_interval_s of data (docs/view.md, measured in tests/system/test_view_crash.py)
            options = MCAPWriteOptions(compression=MCAPCompression.Lz4, chunk_size=self.settings.chunk_size_bytes)
            try:
                self._writer = foxglove.open_mcap(self.mcap_path, allow_overwrite=self._overwrite,
                                                  context=ctx, writer_options=options)
            except Exception as exc:  # FoxgloveError (a RuntimeError): exists, not writable, ...
                raise HuskylocError(f"view.record: cannot write {self.mcap_path}: {exc}") from exc
            self._writer.write_metadata("huskyloc.clock", {"wall_minus_mono_ns": str(self.wall_minus_mono_ns)})
            self._writer.write_metadata("huskyloc.run", {"verb": self.verb, "primary_pose": self.primary_pose})
        if self.settings.enabled:
            host = self.settings.host
            try:
                self._server = foxglove.start_server(
                    name=f"huskyloc {self.verb}", host=host, port=self.settings.port, context=ctx,
                    server_listener=_SubscribeListener(self._republish),
                    message_backlog_size=self.settings.client_backlog)
            except Exception as exc:  # a port in use, a host that does not resolve
                if self._writer is not None:
                    self._writer.close()
                raise HuskylocError(f"view: cannot serve on {host}:{self.settings.port}: {exc}") from exc
            self.port = int(self._server.port)
            if not is_loopback_host(host):
                log.warning("view.bind_non_loopback", host=host, port=self.port,
                            note="the live view is reachable from the network; no authentication")
            log.info("view.server_started", url=f"ws://{_url_host(host)}:{self.port}", verb=self.verb)
        # channels are made on their first message (on the publisher thread): a recording and
        # a client's advertise list hold only what this verb publishes
        worker = PublisherWorker(self.settings, context=ctx, writer=self._writer, republish=self._republish,
                                 stats=self.stats, primary_pose=self.primary_pose, camera_mount=self.camera_mount,
                                 to_ns=self.to_ns, clock=self._clock, frame_done=self._frame_done)
        self._thread = threading.Thread(target=worker.run, args=(self._queue,), name="view-publisher",
                                        daemon=True)
        self._thread.start()
        if self.mcap_path is not None:
            log.info("view.recording", path=str(self.mcap_path), verb=self.verb)

    # -- what the daemons call (control thread; never blocks) ----------------------------------
    def camera(self, image_bgr: npt.NDArray[np.uint8], t_mono_s: float) -> None:
        """A camera frame the service used; JPEG-encoded on the publisher thread, at most
        ``camera_max_hz`` (by the frames' own times)."""
        if not self.active:
            return
        if t_mono_s - self._last_camera_s < 1.0 / self.settings.camera_max_hz:
            self.stats["skipped_camera_rate"] += 1
            return
        with self._frames_lock:
            if self._frames_in_flight >= MAX_FRAMES_IN_FLIGHT:
                self.stats["dropped_frames_in_flight"] += 1
                return
            self._frames_in_flight += 1
        self._last_camera_s = t_mono_s
        # a copy: the caller may reuse its buffer while the frame waits
        if not self._put(("camera", np.array(image_bgr, copy=True), t_mono_s)):
            with self._frames_lock:
                self._frames_in_flight -= 1

    def camera_jpeg(self, jpeg: bytes, t_mono_s: float) -> None:
        """An already encoded frame (a dataset's image): no rate limit, no re-encoding."""
        if self.active:
            self._put(("jpeg", bytes(jpeg), t_mono_s))

    def pose(self, kind: str, x_m: float, y_m: float, yaw_rad: float, t_mono_s: float) -> None:
        """``kind`` in :data:`POSE_KINDS`; the primary kind also moves ``map → base_link``."""
        if kind not in POSE_KINDS:
            raise ValueError(f"pose kind: expected one of {POSE_KINDS}, got {kind!r}")
        if self.active:
            self._put(("pose", kind, float(x_m), float(y_m), float(yaw_rad), t_mono_s))

    def occupancy(self, occupancy: OccupancyMap, inflated: OccupancyMap | None = None,
                  t_mono_s: float | None = None) -> None:
        """The map (and the inflated map); call again when it changes."""
        if self.active:
            self._put(("map", occupancy, inflated, self._t(t_mono_s)))

    def route(self, waypoints: Sequence[tuple[float, float, str]], tolerance_m: float,
              t_mono_s: float | None = None) -> None:
        """The waypoints ``(x_m, y_m, name)`` in visiting order; ``tolerance_m`` sizes their discs."""
        if self.active:
            self._put(("route", [(float(x), float(y), str(n)) for x, y, n in waypoints], tolerance_m,
                       self._t(t_mono_s)))

    def planned_path(self, points: Sequence[tuple[float, float]], t_mono_s: float | None = None) -> None:
        if self.active:
            self._put(("plan", [(float(x), float(y)) for x, y in points], self._t(t_mono_s)))

    def sample(self, x_m: float, y_m: float, t_mono_s: float) -> None:
        """A captured sample's position (drawn as a point)."""
        if self.active:
            self._put(("sample", float(x_m), float(y_m), t_mono_s))

    def status(self, t_mono_s: float | None, **fields: Any) -> None:
        """The JSON status (see :data:`huskyloc.view.messages.STATUS_SCHEMA`); ``None``: now."""
        if self.active:
            self._put(("status", {"verb": self.verb, **fields}, self._t(t_mono_s)))

    def log_event(self, event: Mapping[str, Any], t_mono_s: float | None = None) -> None:
        """A structlog event (from :class:`huskyloc.view.logs.ViewLogForwarder`), stamped on the
        daemon's clock like everything else (a sim run's stepped time included)."""
        if self.active and threading.current_thread() is not self._thread:
            self._put(("log", dict(event), self.to_ns(self._t(t_mono_s))))

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until everything queued so far is logged and the recording flushed (tests,
        export); False if that took longer than ``timeout_s``."""
        if not self.active or self._thread is None:
            return True
        done = threading.Event()
        try:
            self._queue.put(("flush", done), timeout=timeout_s)
        except queue.Full:
            return False
        return done.wait(timeout_s)

    def close(self, timeout_s: float = 10.0) -> None:
        """Drain the queue, write the last segments, finish the MCAP file, stop the server. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            try:
                self._queue.put(STOP, timeout=timeout_s)
            except queue.Full:
                log.warning("view.close_queue_full")
            self._thread.join(timeout_s)
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception as exc:  # a full disk must not turn a clean stop into a crash
                log.warning("view.recording_close_failed", path=str(self.mcap_path), error=str(exc))
        if self._server is not None:
            self._server.stop()
        if self.active:
            log.info("view.closed", verb=self.verb, mcap=str(self.mcap_path) if self.mcap_path else None,
                     **self.stats)

    def __enter__(self) -> ViewPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers (control thread) --------------------------------------------------------------
    def _t(self, t_mono_s: float | None) -> float:
        return self._clock() if t_mono_s is None else t_mono_s

    def to_ns(self, t_mono_s: float) -> int:
        """Epoch nanoseconds of a monotonic time (how messages are stamped)."""
        return round(t_mono_s * 1e9) + self.wall_minus_mono_ns

    def _put(self, item: tuple[Any, ...]) -> bool:
        if self._closed:
            return False
        try:
            if self._blocking:
                self._queue.put(item)
            else:
                self._queue.put_nowait(item)
        except queue.Full:
            self.stats["dropped_queue_full"] += 1
            return False
        self.stats["queued"] += 1
        return True

    def _frame_done(self) -> None:
        """A camera frame left the queue (publisher thread)."""
        with self._frames_lock:
            self._frames_in_flight -= 1


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host
