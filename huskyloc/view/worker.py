"""The publisher thread of :class:`huskyloc.view.publisher.ViewPublisher`: takes the queued
tuples, builds the messages (JPEG encoding included), logs them to the SDK's channels, keeps
the latched messages and the driven paths, sends new path segments and sample batches every
``SCENE_PERIOD_S`` and closes an MCAP chunk every ``flush_interval_s``.

Everything here runs on that one thread; the control thread only puts tuples on the queue.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog

from huskyloc.view import messages as fm
from huskyloc.view.settings import ViewSettings
from huskyloc.view.topics import PATHS, json_bytes, make_channel

__all__ = ["MAX_PATH_POINTS", "PATH_STEP_M", "SCENE_PERIOD_S", "STOP", "PublisherWorker"]

log = structlog.get_logger(__name__)

#: driven paths keep at most this many points each; beyond, every other point is dropped
MAX_PATH_POINTS = 4000
#: a new path point only when the robot moved this far (or turned a path segment's worth of time)
PATH_STEP_M = 0.01
#: new path segments and sample batches go out at most this often
SCENE_PERIOD_S = 0.5

#: the queue item that ends the thread (after a last scene and flush)
STOP = ("stop",)


@dataclass
class _Path:
    color: str
    points: list[tuple[float, float]]
    published: int = 0  # points[:published] have gone out (the next segment repeats the last one)
    segments: int = 0

    def add(self, x_m: float, y_m: float) -> None:
        if self.points:
            px, py = self.points[-1]
            if math.hypot(x_m - px, y_m - py) < PATH_STEP_M:
                return
        self.points.append((x_m, y_m))
        if len(self.points) > MAX_PATH_POINTS:  # bounded memory on a long run: thin the old part
            keep = self.points[: self.published][::2] + self.points[self.published:]
            self.published = len(self.points[: self.published][::2])
            self.points = keep


class PublisherWorker:
    """The state of the publisher thread; :meth:`run` is its body. ``stats`` is the publisher's
    own dict (this thread counts ``published``, ``errors`` and ``flushes`` in it);
    ``frame_done`` is called once per camera frame taken off the queue."""

    def __init__(self, settings: ViewSettings, *, context: Any, writer: Any, republish: threading.Event,
                 stats: dict[str, int], primary_pose: str, camera_mount: tuple[float, float, float, float],
                 to_ns: Callable[[float], int], clock: Callable[[], float], frame_done: Callable[[], None]):
        self.settings = settings
        self._context = context
        self._writer = writer
        self._republish = republish
        self.stats = stats
        self.primary_pose = primary_pose
        self.camera_mount = camera_mount
        self._to_ns = to_ns
        self._clock = clock
        self._frame_done = frame_done
        self._ch: dict[str, Any] = {}
        self._latest_ns = 0
        self._static_sent = False
        self._latched: dict[str, list[tuple[Any, int]]] = {}
        self._paths = {kind: _Path("truth" if kind == "truth" else "estimate", []) for kind in PATHS}
        self._samples: list[tuple[float, float]] = []
        self._sample_batches = 0
        self._scene_due_s = 0.0
        self._flush_due_s = 0.0

    def run(self, items: queue.Queue[tuple[Any, ...]]) -> None:
        while True:
            try:
                item = items.get(timeout=min(self.settings.flush_interval_s, SCENE_PERIOD_S))
            except queue.Empty:
                item = None
            if item is STOP:
                self._periodic(force=True)
                return
            if item is not None:
                try:
                    self._handle(item)
                except Exception as exc:  # one bad message must not end the view
                    self.stats["errors"] += 1
                    if self.stats["errors"] <= 5:
                        log.warning("view.publish_failed", kind=item[0], error=repr(exc))
            self._periodic(force=False)

    def _now_ns(self) -> int:
        """The stamp of what the publisher itself sends (scene segments, latched copies): the
        newest data stamp so far (an export's time is its samples'), else the clock."""
        return self._latest_ns or self._to_ns(self._clock())

    def _handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "camera":
            _, image, t_mono_s = item
            try:
                self._log_camera(image, t_mono_s)
            finally:
                self._frame_done()
        elif kind == "jpeg":
            t_ns = self._to_ns(item[2])
            self._log("/camera/image", fm.compressed_image(item[1], t_ns), t_ns)
        elif kind == "pose":
            self._log_pose(*item[1:])
        elif kind == "map":
            _, occupancy, inflated, t_mono_s = item
            t_ns = self._to_ns(t_mono_s)
            self._latch("/map", fm.grid_message(occupancy, t_ns), t_ns)
            if inflated is not None:
                self._latch("/map/inflated", fm.grid_message(inflated, t_ns), t_ns)
        elif kind == "route":
            _, waypoints, tolerance_m, t_mono_s = item
            t_ns = self._to_ns(t_mono_s)
            self._latch("/scene/route", fm.route_update(waypoints, t_ns, tolerance_m), t_ns)
        elif kind == "plan":
            t_ns = self._to_ns(item[2])
            self._latch("/scene/plan", fm.scene_update([fm.path_entity("plan", item[1], t_ns, "planned")]), t_ns)
        elif kind == "sample":
            self._samples.append((item[1], item[2]))
        elif kind == "status":
            t_ns = self._to_ns(item[2])
            self._log("/status", json_bytes(item[1]), t_ns)
        elif kind == "log":
            self._log("/log", fm.log_message(item[1], item[2]), item[2])
        elif kind == "flush":
            self._periodic(force=True)
            item[1].set()

    def _log_camera(self, image: npt.NDArray[np.uint8], t_mono_s: float) -> None:
        import cv2

        ok, jpeg = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), self.settings.jpeg_quality])
        if not ok:
            raise ValueError("JPEG encoding failed")
        t_ns = self._to_ns(t_mono_s)
        self._log("/camera/image", fm.compressed_image(jpeg.tobytes(), t_ns), t_ns)

    def _log_pose(self, kind: str, x_m: float, y_m: float, yaw_rad: float, t_mono_s: float) -> None:
        t_ns = self._to_ns(t_mono_s)
        frame = fm.ODOM_FRAME if kind == "odometry" else fm.MAP_FRAME
        self._log(f"/pose/{kind}", fm.pose_in_frame(x_m, y_m, yaw_rad, t_ns, frame), t_ns)
        if kind == self.primary_pose:
            self._log("/tf", fm.frame_transform(frame, fm.BASE_FRAME, x_m, y_m, yaw_rad, t_ns), t_ns)
        if kind in self._paths:
            self._paths[kind].add(x_m, y_m)

    def _log(self, topic: str, message: Any, t_ns: int) -> None:
        if not self._static_sent and topic not in ("/log", "/tf"):
            # base_link → camera, stamped with the first data message (an export's time is its samples')
            self._static_sent = True
            x, y, z, yaw = self.camera_mount
            self._latch("/tf", fm.frame_transform(fm.BASE_FRAME, fm.CAMERA_FRAME, x, y, yaw, t_ns, z_m=z), t_ns)
        channel = self._ch.get(topic)
        if channel is None:
            channel = self._ch[topic] = make_channel(topic, self._context)
        channel.log(message, log_time=t_ns)
        self.stats["published"] += 1
        self._latest_ns = max(self._latest_ns, t_ns)

    def _latch(self, topic: str, message: Any, t_ns: int | None = None) -> None:
        """Log, and keep for a client that subscribes later (the static transform keeps a list
        of one; the map and the route are replaced by their newest message)."""
        stamp = self._now_ns() if t_ns is None else t_ns
        self._latched[topic] = [(message, stamp)]
        self._log(topic, message, stamp)

    def _periodic(self, *, force: bool) -> None:
        # real time, not the daemon's clock: a stepped simulation's clock races or stands still
        now_s = time.monotonic()
        if force or now_s >= self._scene_due_s:
            self._scene_due_s = now_s + SCENE_PERIOD_S
            self._publish_scene()
        if self._republish.is_set():
            self._republish.clear()
            self._publish_latched()
        if self._writer is not None and (force or now_s >= self._flush_due_s):
            self._flush_due_s = now_s + self.settings.flush_interval_s
            self._writer.flush()
            self.stats["flushes"] += 1

    def _publish_scene(self) -> None:
        t_ns = self._now_ns()
        entities = []
        for kind, path in self._paths.items():
            start = max(path.published - 1, 0)  # repeat the last point: the line stays continuous
            if len(path.points) - start < 2 or path.published == len(path.points):
                continue
            entities.append(fm.path_entity(f"{PATHS[kind]}/{path.segments}", path.points[start:], t_ns, path.color))
            path.segments += 1
            path.published = len(path.points)
        if entities:
            self._log("/scene/driven", fm.scene_update(entities), t_ns)
        if self._samples:
            entity = fm.points_entity(f"samples/{self._sample_batches}", self._samples, t_ns, "sample")
            self._sample_batches += 1
            self._samples = []
            self._log("/scene/samples", fm.scene_update([entity]), t_ns)

    def _publish_latched(self) -> None:
        """For a new live subscriber: the latched messages and the whole driven paths so far."""
        for topic, items in self._latched.items():
            for message, _stamp in items:
                self._log(topic, message, self._now_ns())
        t_ns = self._now_ns()
        whole = [fm.path_entity(f"{PATHS[kind]}/all", path.points, t_ns, path.color)
                 for kind, path in self._paths.items() if len(path.points) >= 2]
        if whole:
            self._log("/scene/driven", fm.scene_update(whole), t_ns)
