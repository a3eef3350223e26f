"""The daemons' side of the view: thin adapters that turn what a daemon already has at its
natural points into :class:`~huskyloc.view.publisher.ViewPublisher` calls (each call only
queues; see the publisher).

- :class:`NavView` is a :class:`~huskyloc.nav.types.NavListener` (recorders are listeners,
  STYLE.md): per tick the belief, odometry, the newest ground truth and the status; per
  "estimate pose" the estimate; per waypoint event the status.
- :class:`CaptureView`: ``on_cycle`` per camera frame (frame, pose, odometry, status) and
  ``on_sample`` per sample handed to the writer.
- :func:`open_view`: the publisher for a verb from the ``view`` settings, the map and route
  published once, structlog forwarded to ``/log`` while it is open.
- :func:`start_nav_view`: all of that for ``huskyloc nav`` in one call (a :class:`NavView` to
  add to the listeners and ``close()`` at the end), camera frames tapped from the localiser;
  :func:`start_capture_view` the same for a capture session (``session-N.mcap`` in the dataset);
  :func:`start_sim_view` for ``sim devices`` (live only: the simulated robot's true pose).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drivers.geometry import Pose2D
from drivers.types import BaseStatus, Frame, Odometry
from huskyloc.nav.types import NavListener, PoseEstimate, TickSample, Waypoint
from huskyloc.occupancy import OccupancyMap
from huskyloc.view.logs import forward_logs
from huskyloc.view.publisher import ViewPublisher
from huskyloc.view.settings import ViewSettings, settings_from_config

if TYPE_CHECKING:  # the planner brings networkx, which capture has no use for
    from huskyloc.nav.planner import Plan

__all__ = ["CaptureView", "NavView", "SimView", "open_view", "start_capture_view", "start_nav_view", "start_sim_view",
           "tap_frames"]


class NavView(NavListener):
    """``NavView(publisher, truth=recorder.truth, base_status=base.status)`` among the navigator's listeners."""

    def __init__(self, publisher: ViewPublisher, *, truth: Any = None,
                 base_status: Callable[[], BaseStatus] | None = None, closer: ExitStack | None = None):
        self.publisher = publisher
        self._closer = closer
        self.truth = truth  # huskyloc.nav.route.GroundTruth: poll() -> Pose2D | None, read only
        self.base_status = base_status
        self._waypoint: Waypoint | None = None
        self._visit: int | None = None
        self._last_truth_t: float | None = None
        self._distance_m: float | None = None
        self._inference_s: float | None = None

    def on_tick(self, sample: TickSample) -> None:
        pub = self.publisher
        if not pub.active:
            return
        if sample.estimated is not None:
            est = sample.estimated
            pub.pose("belief", est.x_m, est.y_m, est.yaw_rad, sample.t_mono_s)
            if self._waypoint is not None:
                self._distance_m = math.hypot(self._waypoint.x_m - est.x_m, self._waypoint.y_m - est.y_m)
        if sample.odometry is not None:
            odo = sample.odometry
            pub.pose("odometry", odo.x_m, odo.y_m, odo.yaw_rad, odo.t_mono_s)
        true = self.truth.poll() if self.truth is not None else None
        if true is not None and true.t_mono_s != self._last_truth_t:
            self._last_truth_t = true.t_mono_s
            pub.pose("truth", true.x_m, true.y_m, true.yaw_rad, true.t_mono_s)
        self._status(sample.t_mono_s, sample.phase)

    def on_estimate(self, visit: int, estimate: PoseEstimate, distance_m: float) -> None:
        self._distance_m, self._inference_s = distance_m, estimate.inference_s
        self.publisher.pose("estimate", estimate.x_m, estimate.y_m, estimate.yaw_rad, estimate.t_mono_s)

    def on_waypoint(self, visit: int, waypoint: Waypoint, event: str, t_mono_s: float) -> None:
        self._visit, self._waypoint = visit, waypoint
        self._status(t_mono_s, f"waypoint_{event}")

    def on_plan(self, visit: int, plan: Plan, reason: str) -> None:
        """The planner's path (map-frame vertices, current pose first) for ``/scene/plan``, on
        every plan and replan (:class:`huskyloc.nav.follow.PlanListener`)."""
        self.publisher.planned_path(plan.vertices)

    def close(self) -> None:
        """Stop forwarding logs and finish the recording (what :func:`start_nav_view` opened)."""
        if self._closer is not None:
            self._closer.close()
        else:
            self.publisher.close()

    def _status(self, t_mono_s: float, state: str) -> None:
        if not self.publisher.active:
            return
        beacon_age_s = t_mono_s - self._last_truth_t if self._last_truth_t is not None else None
        self.publisher.status(
            t_mono_s, state=state, waypoint=self._visit,
            waypoint_name=self._waypoint.name if self._waypoint is not None else None,
            distance_m=self._distance_m, inference_s=self._inference_s, beacon_age_s=beacon_age_s,
            base=self.base_status() if self.base_status is not None else None)


class CaptureView:
    """The capture daemon's hook: one ``on_cycle`` per camera frame, one ``on_sample`` per sample."""

    def __init__(self, publisher: ViewPublisher, mode: str, *, base_status: Callable[[], BaseStatus] | None = None,
                 closer: ExitStack | None = None):
        self.publisher = publisher
        self.mode = mode
        self.base_status = base_status
        self.samples = 0
        self._closer = closer

    def close(self) -> None:
        """The last status (every sample counted), then stop forwarding logs and finish the
        recording (what :func:`start_capture_view` opened)."""
        self.publisher.status(None, state="finished", mode=self.mode, samples=self.samples)
        if self._closer is not None:
            self._closer.close()
        else:
            self.publisher.close()

    def on_cycle(self, frame: Frame | None, pose: Pose2D | None, odometry: Odometry | None, now_s: float,
                 *, state: str = "running") -> None:
        pub = self.publisher
        if not pub.active:
            return
        if frame is not None:
            pub.camera(frame.image_bgr, frame.t_mono_s)
        if pose is not None:
            pub.pose("truth", pose.x_m, pose.y_m, pose.yaw_rad, pose.t_mono_s)
        if odometry is not None:
            pub.pose("odometry", odometry.x_m, odometry.y_m, odometry.yaw_rad, odometry.t_mono_s)
        pub.status(now_s, state=state, mode=self.mode, samples=self.samples,
                   beacon_age_s=now_s - pose.t_mono_s if pose is not None else None,
                   base=self.base_status() if self.base_status is not None else None)

    def submitting(self, submit: Callable[[Any], bool]) -> Callable[[Any], bool]:
        """``submit`` (the writer queue's), showing each sample it takes (a dataset Sample)."""
        def shown(sample: Any) -> bool:
            taken = submit(sample)
            if taken:
                self.on_sample(sample.x_m, sample.y_m, sample.t_mono_s)
            return taken
        return shown

    def on_sample(self, x_m: float, y_m: float, t_mono_s: float) -> None:
        self.samples += 1
        self.publisher.sample(x_m, y_m, t_mono_s)


@contextmanager
def open_view(settings: ViewSettings, *, verb: str, mcap_path: Path | None, primary_pose: str,
              occupancy: OccupancyMap | None = None, inflated: OccupancyMap | None = None,
              waypoints: Sequence[tuple[float, float, str]] = (), tolerance_m: float = 0.5,
              camera_mount: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
              overwrite: bool = False, clock: Callable[[], float] = time.monotonic) -> Iterator[ViewPublisher]:
    """The publisher for one daemon run; closed (recording finished) on every way out.
    ``clock``: the daemon's (a simulator's clock in a sim run), which stamps everything."""
    with ExitStack() as stack:
        publisher = stack.enter_context(ViewPublisher(
            settings, mcap_path=mcap_path, verb=verb, primary_pose=primary_pose, camera_mount=camera_mount,
            overwrite=overwrite, clock=clock))
        stack.enter_context(forward_logs(publisher))
        if occupancy is not None:
            publisher.occupancy(occupancy, inflated, clock())
        if waypoints:
            publisher.route(waypoints, tolerance_m, clock())
        yield publisher


class _FrameTap:
    """A localiser that shows each frame it is given (``/camera/image``) before estimating."""

    def __init__(self, localiser: Any, publisher: ViewPublisher):
        self.localiser = localiser
        self.publisher = publisher

    def estimate(self, frame: Frame) -> PoseEstimate:
        self.publisher.camera(frame.image_bgr, frame.t_mono_s)
        estimate: PoseEstimate = self.localiser.estimate(frame)
        return estimate


def tap_frames(source: Any, publisher: ViewPublisher) -> None:
    """Publish the frames a camera pose source (``localiser``, or ``fused``'s measurement) uses:
    its localiser is wrapped; a beacon source reads no frames and is left alone."""
    from huskyloc.nav.pose_sources import FusedPoseSource, LocaliserPoseSource

    target = source.measure if isinstance(source, FusedPoseSource) else source
    if isinstance(target, LocaliserPoseSource) and publisher.active:
        target.localiser = _FrameTap(target.localiser, publisher)


def start_nav_view(config: Any, run_dir: Path, *, occupancy: OccupancyMap, waypoints: Sequence[Waypoint],
                   truth: Any, base: Any, source: Any, clock: Callable[[], float]) -> NavView:
    """The view of one nav run: ``run_dir/run.mcap`` (``view.record``), the live server
    (``view.enabled``), map + inflated map + route published, logs forwarded, frames tapped.
    Add the result to the navigator's listeners; ``close()`` it after the report is written."""
    settings = settings_from_config(config.view)
    stack = ExitStack()
    inflated = occupancy.inflate(config.nav.footprint_radius_m + config.map.inflation_margin_m)
    publisher = stack.enter_context(open_view(
        settings, verb="nav", mcap_path=run_dir / "run.mcap", primary_pose="belief", occupancy=occupancy,
        inflated=inflated, waypoints=[(w.x_m, w.y_m, w.name) for w in waypoints],
        tolerance_m=config.nav.distance_tolerance_m, camera_mount=_camera_mount(config),
        overwrite=True, clock=clock))  # a --report DIR run again replaces report.json, and its recording
    tap_frames(source, publisher)
    return NavView(publisher, truth=truth, base_status=base.status, closer=stack)


def start_capture_view(config: Any, root: Path, session: int, mode: str, *, occupancy: OccupancyMap | None,
                       inflated: OccupancyMap | None, clock: Callable[[], float],
                       base_status: Callable[[], BaseStatus] | None = None) -> CaptureView:
    """The view of one capture session: ``root/session-N.mcap`` (``view.record``), the live
    server (``view.enabled``), the map and the guard's inflated map published, logs forwarded."""
    stack = ExitStack()
    publisher = stack.enter_context(open_view(
        settings_from_config(config.view), verb="capture", mcap_path=root / f"session-{session}.mcap",
        primary_pose="truth", occupancy=occupancy, inflated=inflated, camera_mount=_camera_mount(config),
        # a session number is reused only after a session that wrote no sample: its recording goes
        overwrite=True, clock=clock))
    return CaptureView(publisher, mode, base_status=base_status, closer=stack)


class SimView:
    """``sim devices``: the simulated robot's true pose, 10 times a second, from a thread of
    its own (that command's loop only reports every 10 s); live only, it has no run folder."""

    PERIOD_S = 0.1

    def __init__(self, publisher: ViewPublisher, sim: Any, closer: ExitStack):
        self.publisher = publisher
        self.sim = sim
        self._closer = closer
        self._done = threading.Event()
        self._thread: threading.Thread | None = None
        if publisher.active:
            self._thread = threading.Thread(target=self._run, name="view-sim", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._done.wait(self.PERIOD_S):
            pose = self.sim.ground_truth()
            self.publisher.pose("truth", pose.x_m, pose.y_m, pose.yaw_rad, pose.t_mono_s)
            self.publisher.status(pose.t_mono_s, state="running", collisions=int(self.sim.robot.collisions))

    def close(self) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self._closer.close()


def start_sim_view(config: Any, sim: Any) -> SimView:
    """The live view of ``sim devices`` (``view.enabled``; ``view.record`` does not apply)."""
    from drivers.sim.mapgen import FREE_THRESH, OCCUPIED_THRESH

    settings = dataclasses.replace(settings_from_config(config.view), record=False)
    occupancy = None
    if settings.enabled:  # the world's own raster, as huskyloc.safety.load_map makes it
        grid = sim.occupancy()
        occupancy = OccupancyMap.from_pixels(grid.pixels, grid.resolution_m, (*grid.origin_xy, 0.0),
                                             occupied_thresh=OCCUPIED_THRESH, free_thresh=FREE_THRESH)
    stack = ExitStack()
    publisher = stack.enter_context(open_view(settings, verb="sim devices", mcap_path=None, primary_pose="truth",
                                              occupancy=occupancy, clock=sim.clock.monotonic))
    return SimView(publisher, sim, stack)


def _camera_mount(config: Any) -> tuple[float, float, float, float]:
    x_m, y_m = config.pose.camera_offset_m
    return (float(x_m), float(y_m), 0.0, 0.0)
