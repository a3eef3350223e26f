"""The route log and the report of a navigation run.

Files in the run directory (``--report DIR``, else ``nav.log_dir/<UTC time>``)::

    route.csv        one row per control tick: command, odometry, the navigator's belief
                     (last estimate moved on by odometry) and the newest ground-truth pose
    estimates.csv    one row per "estimate pose" step, with the ground truth at that time
    estimated.tum    the belief per tick  } TUM trajectories (``t x y z qx qy qz qw``) for
    true.tum         every ground-truth fix } ``evo_traj tum estimated.tum true.tum --plot``
    estimates.tum    the pose-source outputs
    report.json      per waypoint visit: closest true and estimated approach, planned length
                     (``nav.planner: grid``), driven length (odometry), replans; means; duration
    route.png        the route over the map (the paper's Figure 8; :mod:`huskyloc.nav.plot`)

"Closest true approach" of a visit is the smallest distance between the waypoint and the
ground-truth track while the navigator pursued that waypoint; "closest estimated approach"
the smallest distance between the waypoint and the pose source's estimates in that time (the
last one is below T_d when the waypoint was reached), as in the paper's live test.
"Planned" is the length of the visit's first plan; every later plan of the visit is a replan;
"driven" is the odometric path length while the visit lasted (it includes replanned detours).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Protocol

import structlog

from drivers.geometry import Pose2D, angle_diff
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.nav.algorithm import NavResult
from huskyloc.nav.types import NavListener, PoseEstimate, TickSample, Waypoint

if TYPE_CHECKING:  # the planner (networkx) is imported only where a run plans
    from huskyloc.nav.planner import Plan

__all__ = ["BeaconTruth", "GroundTruth", "RouteRecorder", "build_report", "write_report"]

log = structlog.get_logger(__name__)

ROUTE_FIELDS = ("t_mono_s", "visit", "phase", "cmd_linear_mps", "cmd_angular_radps",
                "odom_x_m", "odom_y_m", "odom_yaw_rad", "est_x_m", "est_y_m", "est_yaw_rad",
                "true_t_mono_s", "true_x_m", "true_y_m", "true_yaw_rad")
ESTIMATE_FIELDS = ("t_mono_s", "visit", "source", "x_m", "y_m", "yaw_rad", "inference_s",
                   "measurement_accepted", "distance_m", "true_x_m", "true_y_m", "true_yaw_rad",
                   "error_m", "error_deg")


class GroundTruth(Protocol):
    def poll(self) -> Pose2D | None:
        """The newest true pose (``t_mono_s`` set), or None if there is none."""
        ...

    def at(self, t_mono_s: float) -> Pose2D | None:
        """The true pose at ``t_mono_s`` if known (interpolated), else the newest."""
        ...


class BeaconTruth:
    """Ground truth from the beacon's map-frame poses (logged always, used for control only
    when ``nav.pose_source`` is ``beacon``). Read only: the navigator's position hook
    (:func:`huskyloc.safety.beacon_position`) updates the poses once per tick."""

    def __init__(self, poses: BeaconPoses):
        self.poses = poses

    def poll(self) -> Pose2D | None:
        return self.poses.latest()

    def at(self, t_mono_s: float) -> Pose2D | None:
        found = self.poses.pose_at(t_mono_s)
        if found is not None:
            return found[0]
        return self.poll()


@dataclass
class _Visit:
    waypoint: Waypoint
    t_start_s: float
    t_end_s: float | None = None
    reached: bool = False
    closest_true_m: float | None = None
    closest_estimated_m: float | None = None
    estimates: int = 0
    planned_m: float | None = None
    replans: int = 0
    driven_m: float = 0.0


@dataclass
class _Tracks:
    true: list[Pose2D] = field(default_factory=list)
    belief: list[Pose2D] = field(default_factory=list)
    estimates: list[PoseEstimate] = field(default_factory=list)
    inference_s: list[float] = field(default_factory=list)
    errors_m: list[float] = field(default_factory=list)


class RouteRecorder(NavListener):
    """Writes the route log as the robot drives and keeps what the report needs."""

    def __init__(self, run_dir: Path, truth: GroundTruth | None):
        self.run_dir = run_dir
        self.truth = truth
        run_dir.mkdir(parents=True, exist_ok=True)
        self._files: list[IO[str]] = []
        self._route = self._csv("route.csv", ROUTE_FIELDS)
        self._estimates = self._csv("estimates.csv", ESTIMATE_FIELDS)
        self._tum = {name: self._open(f"{name}.tum") for name in ("estimated", "true", "estimates")}
        self.visits: list[_Visit] = []
        self.tracks = _Tracks()
        #: (visit, plan, reason) for every plan the navigator made, in order (for the plot)
        self.plans: list[tuple[int, Plan, str]] = []
        self._last_odometry_xy: tuple[float, float] | None = None
        self._last_true_t: float | None = None
        self._ticks = 0

    def _open(self, name: str) -> IO[str]:
        handle = (self.run_dir / name).open("w", encoding="utf-8", newline="")
        self._files.append(handle)
        return handle

    def _csv(self, name: str, fields: tuple[str, ...]) -> Any:
        writer = csv.writer(self._open(name))
        writer.writerow(fields)
        return writer

    # -- listener -------------------------------------------------------------------------------
    def on_waypoint(self, visit: int, waypoint: Waypoint, event: str, t_mono_s: float) -> None:
        if event == "start":
            self.visits.append(_Visit(waypoint, t_mono_s))
            # where the robot truly is as the visit starts counts too: a visit given up at once
            # (no path from the estimate) has no later fix, and still has a closest approach
            true = self._poll_truth()
            if true is not None and self.visits[-1].closest_true_m is None:
                self.visits[-1].closest_true_m = math.hypot(true.x_m - waypoint.x_m, true.y_m - waypoint.y_m)
            return
        current = self.visits[visit]
        current.t_end_s = t_mono_s
        current.reached = event == "reached"
        self.flush()

    def on_tick(self, sample: TickSample) -> None:
        true = self._poll_truth()
        odom, est = sample.odometry, sample.estimated
        self._route.writerow([
            _f(sample.t_mono_s), sample.visit, sample.phase, _f(sample.linear_mps), _f(sample.angular_radps),
            *(_f(v) for v in ((odom.x_m, odom.y_m, odom.yaw_rad) if odom else (None,) * 3)),
            *(_f(v) for v in ((est.x_m, est.y_m, est.yaw_rad) if est else (None,) * 3)),
            *(_f(v) for v in ((true.t_mono_s, true.x_m, true.y_m, true.yaw_rad) if true else (None,) * 4))])
        if est is not None:
            self.tracks.belief.append(est)
            _write_tum(self._tum["estimated"], est)
        if odom is not None:
            if self._last_odometry_xy is not None and self.visits and self.visits[-1].t_end_s is None:
                x0, y0 = self._last_odometry_xy
                self.visits[-1].driven_m += math.hypot(odom.x_m - x0, odom.y_m - y0)
            self._last_odometry_xy = (odom.x_m, odom.y_m)
        self._ticks += 1
        if self._ticks % 100 == 0:
            self.flush()

    def on_estimate(self, visit: int, estimate: PoseEstimate, distance_m: float) -> None:
        self._poll_truth()
        true = self.truth.at(estimate.t_mono_s) if self.truth is not None else None
        error_m = error_deg = None
        if true is not None:
            error_m = math.hypot(estimate.x_m - true.x_m, estimate.y_m - true.y_m)
            error_deg = abs(math.degrees(angle_diff(estimate.yaw_rad, true.yaw_rad)))
            self.tracks.errors_m.append(error_m)
        self._estimates.writerow([
            _f(estimate.t_mono_s), visit, estimate.source, _f(estimate.x_m), _f(estimate.y_m),
            _f(estimate.yaw_rad), _f(estimate.inference_s), int(estimate.measurement_accepted), _f(distance_m),
            *(_f(v) for v in ((true.x_m, true.y_m, true.yaw_rad) if true else (None,) * 3)),
            _f(error_m), _f(error_deg)])
        _write_tum(self._tum["estimates"], estimate.pose)
        self.tracks.estimates.append(estimate)
        if estimate.inference_s > 0:
            self.tracks.inference_s.append(estimate.inference_s)
        if 0 <= visit < len(self.visits):
            v = self.visits[visit]
            v.estimates += 1
            # to the visit's waypoint: with a planner, ``distance_m`` is to the current vertex
            v.closest_estimated_m = _min(v.closest_estimated_m, math.hypot(estimate.x_m - v.waypoint.x_m,
                                                                            estimate.y_m - v.waypoint.y_m))

    def on_plan(self, visit: int, plan: Plan, reason: str) -> None:
        """A plan for ``visit`` (:class:`huskyloc.nav.follow.PlanListener`): the first sets the
        visit's planned length, each later one counts as a replan."""
        self.plans.append((visit, plan, reason))
        if 0 <= visit < len(self.visits):
            v = self.visits[visit]
            if v.planned_m is None:
                v.planned_m = plan.length_m
            else:
                v.replans += 1

    def _poll_truth(self) -> Pose2D | None:
        if self.truth is None:
            return None
        true = self.truth.poll()
        if true is None or true.t_mono_s == self._last_true_t:
            return true
        self._last_true_t = true.t_mono_s
        self.tracks.true.append(true)
        _write_tum(self._tum["true"], true)
        if self.visits and self.visits[-1].t_end_s is None:
            v = self.visits[-1]
            d_m = math.hypot(true.x_m - v.waypoint.x_m, true.y_m - v.waypoint.y_m)
            v.closest_true_m = _min(v.closest_true_m, d_m)
        return true

    def flush(self) -> None:
        for handle in self._files:
            handle.flush()

    def close(self) -> None:
        for handle in self._files:
            handle.close()
        self._files.clear()


def build_report(recorder: RouteRecorder, result: NavResult, *, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``report.json`` content."""
    visits = []
    for i, v in enumerate(recorder.visits):
        t_end = v.t_end_s if v.t_end_s is not None else result.t_end_s
        outcome = result.waypoints[i] if i < len(result.waypoints) else None
        visits.append({
            "visit": i, "name": v.waypoint.name, "x_m": v.waypoint.x_m, "y_m": v.waypoint.y_m,
            "reached": v.reached, "closest_true_m": _r(v.closest_true_m),
            "closest_estimated_m": _r(v.closest_estimated_m), "duration_s": _r(t_end - v.t_start_s),
            "iterations": outcome.iterations if outcome else None, "estimates": v.estimates,
            "planned_m": _r(v.planned_m), "driven_m": _r(v.driven_m), "replans": v.replans,
            "reason": outcome.reason if outcome else "interrupted"})
    tracks = recorder.tracks
    report: dict[str, Any] = {
        "waypoints": visits,
        "mean_closest_true_m": _r(_mean([w["closest_true_m"] for w in visits])),
        "mean_closest_estimated_m": _r(_mean([w["closest_estimated_m"] for w in visits])),
        "duration_s": _r(result.t_end_s - result.t_start_s),
        "reached": sum(1 for w in visits if w["reached"]),
        "visits": len(visits),
        "stopped": result.stopped,
        "estimate_count": len(tracks.estimates),
        "mean_estimate_error_m": _r(_mean(tracks.errors_m)),
        "mean_inference_s": _r(_mean(tracks.inference_s), 5),
    }
    report.update(extra or {})
    return report


def write_report(run_dir: Path, report: dict[str, Any]) -> Path:
    path = run_dir / "report.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def _write_tum(handle: IO[str], pose: Pose2D) -> None:
    half = 0.5 * pose.yaw_rad
    handle.write(f"{pose.t_mono_s:.6f} {pose.x_m:.5f} {pose.y_m:.5f} 0 0 0 {math.sin(half):.6f} {math.cos(half):.6f}\n")


def _f(value: float | None) -> str:
    return "" if value is None else f"{value:.6f}"


def _r(value: float | None, digits: int = 4) -> float | None:
    return None if value is None or not math.isfinite(value) else round(value, digits)


def _min(current: float | None, value: float) -> float:
    return value if current is None else min(current, value)


def _mean(values: list[Any]) -> float | None:
    present = [float(v) for v in values if v is not None]
    return sum(present) / len(present) if present else None
