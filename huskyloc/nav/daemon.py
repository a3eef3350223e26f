"""``huskyloc nav``: the navigation daemon (``ExecStart`` of ``huskyloc-nav.service``).

Order of business, so that nothing moves before everything is known to be right:

1. load and check the waypoints against the occupancy map (DESIGN.md §8.4), load the model
   and check that it belongs to the map in use (DESIGN.md §8.7, :func:`check_model_belongs`:
   map fingerprint, bounds, waypoints; exit 2 unless ``localiser.allow_foreign_model``);
2. open the devices and wait until each answers (base status + fresh odometry, a camera
   frame, a beacon fix); only then ``READY=1``;
3. run Algorithm 1 with the route recorder, the loop watchdog and the systemd listener; a
   lost base link is waited out, stopped, for ``base.reconnect_grace_s`` (:mod:`huskyloc.reconnect`);
4. on every way out — route done, SIGTERM/SIGINT, safety stop, exception — zero the base,
   send ``STOPPING=1``, write ``report.json`` and the route plot, close the devices.

Exit codes: 0 route done or stopped on request; 2 bad input; 1 runtime failure;
:data:`~huskyloc.errors.EXIT_SAFETY_STOP` (3) stopped for safety — the unit lists it in
``RestartPreventExitStatus=`` so that systemd never restarts into motion after an e-stop.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Base
from huskyloc.beacon_pose import BeaconPoses
from huskyloc.config import Config
from huskyloc.devices import DriveDevices, open_devices
from huskyloc.errors import EXIT_SAFETY_STOP, EXIT_WAYPOINTS_MISSED, ConfigError, HuskylocError, SafetyStopError
from huskyloc.model_map import check_model_map
from huskyloc.model_meta import ModelMetadata
from huskyloc.nav.algorithm import Navigator, NavParams, NavResult, SourceHooks, StopRequested
from huskyloc.nav.follow import FollowParams, PlannedNavigator, route_planner
from huskyloc.nav.planner import GridPlanner
from huskyloc.nav.pose_sources import BeaconPoseSource, FusedPoseSource, LocaliserPoseSource, localiser_sigmas
from huskyloc.nav.recovery import RecoveryParams
from huskyloc.nav.route import BeaconTruth, RouteRecorder, build_report, write_report
from huskyloc.nav.types import NavListener, PoseSource
from huskyloc.nav.watchdog import BaseLinkWait, LoopWatchdog, SystemdListener
from huskyloc.nav.waypoints import Route, load_route, validate_route
from huskyloc.occupancy import OccupancyMap
from huskyloc.reconnect import LinkMonitor
from huskyloc.safety import (
    ContactDetector,
    ContactParams,
    StepCorridor,
    StopSignals,
    TurnCheck,
    beacon_position,
    load_map,
)
from huskyloc.systemd import Notifier
from huskyloc.view.hooks import start_nav_view

__all__ = ["NavOutcome", "check_model_belongs", "run_nav"]

log = structlog.get_logger(__name__)


@dataclass
class NavOutcome:
    exit_code: int
    run_dir: Path
    report: dict[str, Any]


def check_model_belongs(config: Config, model_path: Path, meta: ModelMetadata, route: Route,
                        occupancy: OccupancyMap | None) -> None:
    """Refuse (ConfigError, exit 2) a model that does not belong to the map in use, naming both,
    unless ``localiser.allow_foreign_model``; then, and for a model without a map
    fingerprint, warn. Without a map there is nothing to compare (nav refuses it later)."""
    if occupancy is None:
        return
    check = check_model_map(meta, occupancy, points=[(w.x_m, w.y_m) for w in route.waypoints])
    where = occupancy.source or "the map in use"
    for note in check.notes:
        log.warning("nav.model_map_unchecked", model=str(model_path), map=where, note=note)
    if check.ok:
        log.info("nav.model_map_ok", model=str(model_path), map=where, map_fingerprint=check.map_fingerprint[:19])
        return
    trained = "" if meta.maps or not meta.dataset_name else f" (dataset {meta.dataset_name})"
    message = f"model {model_path}{trained} does not belong to map {where}: " + "; ".join(check.problems)
    if config.localiser.allow_foreign_model:
        log.warning("nav.foreign_model_allowed", model=str(model_path), map=where, problems=list(check.problems))
        return
    raise ConfigError(config.source or "<defaults>", "localiser.model",
                      message + " (set localiser.allow_foreign_model: true to drive on it anyway)")


def _waypoint_margin_m(config: Config) -> float:
    """Free room a waypoint needs: the turning footprint plus the map's inflation margin."""
    return config.nav.footprint_radius_m + config.map.inflation_margin_m


def _route_path(config: Config, waypoints: str | None) -> str:
    path = waypoints or config.nav.waypoints
    if not path:
        raise ConfigError(config.source or "<defaults>", "nav.waypoints",
                          "no waypoint file: give --waypoints FILE or set nav.waypoints")
    return path


def _check_timing(config: Config) -> None:
    if config.base.cmd_timeout_s <= 2.0 / config.nav.control_hz:
        raise ConfigError(config.source or "<defaults>", "nav.control_hz",
                          f"{config.nav.control_hz} Hz is too slow for base.cmd_timeout_s "
                          f"{config.base.cmd_timeout_s} s (need two ticks inside the timeout)")


def _run_dir(config: Config, report_dir: str | None) -> Path:
    if report_dir:
        return Path(report_dir)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(config.nav.log_dir) / stamp


def run_nav(config: Config, *, waypoints: str | None = None, report_dir: str | None = None,
            notifier: Notifier | None = None, handle_signals: bool = True) -> NavOutcome:
    """Run the daemon to the end of the route (or a stop); see the module docstring."""
    own_notifier = notifier is None
    notifier = notifier or Notifier.from_environment()
    try:
        # until the route starts a signal abandons the start-up; _drive_route re-points it
        with StopSignals(_stop_before_start, repeat_interrupts=False).installed(handle_signals) as signals:
            return _run(config, waypoints, report_dir, notifier, signals)
    except StopRequested:
        log.info("nav.stopped_before_start")
        notifier.stopping("stopped before the route started")
        return NavOutcome(0, _run_dir(config, report_dir), {"stopped": "stop requested before the route started"})
    finally:
        if own_notifier:
            notifier.close()


def _stop_before_start(signal_name: str) -> None:
    raise StopRequested()


def _run(config: Config, waypoints: str | None, report_dir: str | None, notifier: Notifier,
         signals: StopSignals) -> NavOutcome:
    _check_timing(config)
    route = load_route(_route_path(config, waypoints))
    needs_camera = config.nav.pose_source in ("localiser", "fused")
    needs_beacon = config.nav.pose_source == "beacon" or config.nav.log_ground_truth
    # the map, once, before any device opens (a sim world's from its file alone)
    place = load_map(config, opens=["base", *(["camera"] if needs_camera else []),
                                    *(["beacon"] if needs_beacon else [])])
    localiser = None
    if needs_camera:
        from huskyloc.localiser import Localiser

        localiser = Localiser.from_config(config)
        check_model_belongs(config, localiser.path, localiser.metadata, route,
                            place.occupancy if place is not None else None)
    if place is None:  # every cell would be unknown
        raise ConfigError(config.source or "<defaults>", "map.path",
                          "navigation needs an occupancy map (map_server YAML); none configured")
    occupancy = place.occupancy
    validate_route(route, occupancy, margin_m=_waypoint_margin_m(config))
    # nav.planner: grid: every leg planned now, an unreachable waypoint refused (exit 2)
    planner = route_planner(config, route, occupancy)
    with open_devices(config, camera=needs_camera, beacon=needs_beacon) as opened:
        devices = opened.driving()  # nav opened the base: from here the type says so
        beacon_poses = (BeaconPoses(config.pose, beacon=devices.beacon, base=devices.base)
                        if devices.beacon is not None else None)
        try:
            _wait_ready(config, devices, beacon_poses)
            source = _pose_source(config, devices, localiser, beacon_poses, occupancy)
            return _drive_route(config, devices, route, occupancy, source, beacon_poses, notifier,
                                _run_dir(config, report_dir), signals,
                                model=str(localiser.path) if localiser else None, planner=planner)
        finally:
            devices.base.stop()
            if beacon_poses is not None:
                beacon_poses.close()


def _pose_source(config: Config, devices: DriveDevices, localiser: Any,
                 beacon_poses: BeaconPoses | None, occupancy: OccupancyMap) -> PoseSource:
    if config.nav.pose_source == "beacon":
        assert beacon_poses is not None
        return BeaconPoseSource(beacon_poses)
    assert localiser is not None
    camera_source = LocaliserPoseSource(devices.require_camera(), localiser,
                                        read_timeout_s=config.camera.read_timeout_s)
    if config.nav.pose_source == "localiser":
        return camera_source
    sigma_m, sigma_deg = localiser_sigmas(config.nav.fused, localiser.metadata.metrics)
    log.info("nav.fused_sigmas", localiser_sigma_m=round(sigma_m, 3), localiser_sigma_deg=round(sigma_deg, 2))
    return FusedPoseSource(camera_source, devices.base, config.nav.fused, devices.clock,
                           max_odometry_age_s=config.nav.max_odometry_age_s, sigma_m=sigma_m, sigma_deg=sigma_deg,
                           is_free=occupancy.is_free)


def step_floor_m(config: Config) -> float:
    """The clearance a step of a planned leg keeps: half-way between half the base's width and
    ``nav.step_clearance_m``, which the plan itself keeps (docs/navigation.md "Planner"). The
    plan's segments then pass the step check with room for a heading up to T_a off them and
    for an estimate a centimetre or two off the plan, where one rule for both refused every
    step from a start at the band's edge."""
    nav = config.nav
    return min(nav.step_clearance_m, 0.5 * (0.5 * nav.footprint_width_m + nav.step_clearance_m))


def turn_check(config: Config, occupancy: OccupancyMap) -> TurnCheck:
    """The rotation check (huskyloc.safety.turning): the base's rectangle grown by the margin a
    step keeps at its sides (``nav.step_clearance_m`` beyond half the width)."""
    nav = config.nav
    margin_m = max(0.0, nav.step_clearance_m - 0.5 * nav.footprint_width_m)
    return TurnCheck(occupancy, length_m=nav.footprint_length_m, width_m=nav.footprint_width_m, margin_m=margin_m)


def _source_hooks(config: Config, source: PoseSource, occupancy: OccupancyMap) -> SourceHooks:
    """Estimates while driving and recovery when lost: what ``fused`` offers (None of it for
    the paper's ``localiser`` or for ``beacon``)."""
    if config.nav.pose_source != "fused":
        return SourceHooks()
    assert isinstance(source, FusedPoseSource)
    fused = config.nav.fused
    recovery = None
    if fused.recovery_attempts:
        recovery = RecoveryParams(views=fused.recovery_views, min_votes=fused.recovery_min_votes,
                                  radius_m=fused.recovery_radius_m, radius_deg=fused.recovery_radius_deg,
                                  max_attempts=fused.recovery_attempts)
    return SourceHooks(tracker=source if fused.track_while_moving else None,
                       steer_gain=fused.steer_gain, recoverer=source, recovery=recovery,
                       is_free=occupancy.is_free)


def _wait_ready(config: Config, devices: DriveDevices, beacon_poses: BeaconPoses | None) -> None:
    """Every device answers within ``nav.ready_timeout_s`` (of the devices' clock), or fail."""
    clock, base = devices.clock, devices.base
    deadline_s = clock.monotonic() + config.nav.ready_timeout_s
    waiting: list[str] = []
    while True:
        waiting = []
        if not base.status().connected or base.odometry_fresh(config.nav.max_odometry_age_s) is None:
            waiting.append("base (status and fresh odometry)")
        if beacon_poses is not None:
            beacon_poses.update()
            if beacon_poses.latest() is None:
                waiting.append("beacon (a valid fix with heading)")
        if not waiting:
            break
        if clock.monotonic() > deadline_s:
            raise HuskylocError(f"devices not ready after {config.nav.ready_timeout_s:.0f} s: {', '.join(waiting)}")
        clock.sleep(0.05)
    if devices.camera is not None:
        devices.camera.read(config.camera.read_timeout_s)  # raises DeviceTimeoutError (exit 1)
    log.info("nav.devices_ready")


def _drive_route(config: Config, devices: DriveDevices, route: Route, occupancy: OccupancyMap, source: PoseSource,
                 beacon_poses: BeaconPoses | None, notifier: Notifier, run_dir: Path, signals: StopSignals,
                 *, model: str | None, planner: GridPlanner | None = None) -> NavOutcome:
    base: Base = devices.base
    clock: Clock = devices.clock
    recorder = RouteRecorder(run_dir, BeaconTruth(beacon_poses) if beacon_poses is not None else None)
    watchdog = LoopWatchdog(base, config.nav.watchdog_s, clock=SYSTEM_CLOCK)
    # run.mcap and the live view (docs/view.md): a listener like the recorder
    view = start_nav_view(config, run_dir, occupancy=occupancy, waypoints=route.waypoints, truth=recorder.truth,
                          base=base, source=source, clock=clock.monotonic)
    listeners: list[NavListener] = [recorder, watchdog, SystemdListener(notifier, route.visit_count()), view]
    params = NavParams.from_config(config.nav, cmd_timeout_s=base.cmd_timeout_s)
    contact = ContactDetector(ContactParams.from_config(config.contact))
    position = beacon_position(beacon_poses) if beacon_poses is not None else None
    hooks = _source_hooks(config, source, occupancy)
    turns = turn_check(config, occupancy)
    if planner is None:  # nav.planner: none, the paper's straight legs
        navigator: Navigator = Navigator(
            base, source, clock, params, step_checker=StepCorridor(occupancy, config.nav.step_clearance_m),
            turn_checker=turns, listeners=listeners, contact=contact, position=position, hooks=hooks)
    else:  # plans keep nav.step_clearance_m; a step may come half the side margin nearer
        navigator = PlannedNavigator(base, source, clock, params, planner=planner,
                                     follow=FollowParams.from_config(config.nav),
                                     step_checker=StepCorridor(occupancy, step_floor_m(config)),
                                     turn_checker=turns, listeners=listeners, plan_listeners=[recorder, view],
                                     contact=contact, position=position, hooks=hooks)
    # a lost base link (USB glitch): stopped, wait up to base.reconnect_grace_s for the same base
    link = BaseLinkWait(base, LinkMonitor("base", config.base.reconnect_grace_s, clock), clock=clock,
                        max_odometry_age_s=params.max_odometry_age_s, watchdog=watchdog, notifier=notifier,
                        stop_requested=lambda: navigator.stop_requested)
    link.remember()
    navigator.on_link_lost = link
    exit_code, stopped = 0, ""
    signals.on_stop = lambda _name: navigator.request_stop()  # from here a signal stops the route in order
    watchdog.start()
    notifier.ready(f"navigating {route.source} with {source.name}")
    log.info("nav.ready", route=route.source, pose_source=source.name, run_dir=str(run_dir))
    try:
        navigator.run(route.visits())
    except SafetyStopError as exc:
        exit_code, stopped = EXIT_SAFETY_STOP, str(exc)
        log.error("nav.safety_stop", reason=str(exc))
    finally:
        base.stop()
        watchdog.stop()
        notifier.stopping("stopping")
        result: NavResult = navigator.result
        if stopped and not result.stopped:
            result.stopped = f"safety stop: {stopped}"
        try:
            report = _finish(config, recorder, result, occupancy, run_dir, source.name, model,
                             base_outages_s=link.monitor.outages_s,
                             estimates_while_moving=source.tracked if isinstance(source, FusedPoseSource) else 0)
        finally:
            view.close()
    if exit_code == 0 and not result.stopped and report["reached"] < report["visits"]:
        # the route ran to its end but gave waypoints up: a distinct status, so that a script
        # (or systemd) can tell "done" from "done, but not everywhere"
        exit_code = EXIT_WAYPOINTS_MISSED
        log.warning("nav.waypoints_missed", reached=report["reached"], visits=report["visits"])
    return NavOutcome(exit_code, run_dir, report)


def _finish(config: Config, recorder: RouteRecorder, result: NavResult, occupancy: OccupancyMap,
            run_dir: Path, source_name: str, model: str | None, *,
            base_outages_s: list[float] | None = None, estimates_while_moving: int = 0) -> dict[str, Any]:
    if result.t_end_s == 0.0:
        result.t_end_s = result.t_start_s
    report = build_report(recorder, result, extra={
        "pose_source": source_name, "model": model, "config": config.source,
        # base links lost and back within base.reconnect_grace_s (clock seconds each)
        "base_outages_s": [round(s, 3) for s in base_outages_s or []],
        "distance_tolerance_m": config.nav.distance_tolerance_m,
        "angle_tolerance_deg": config.nav.angle_tolerance_deg, "step_m": config.nav.step_m,
        "planner": config.nav.planner, "recoveries": result.recoveries,
        # localiser frames fused during steps (nav.fused.track_while_moving); 0 for other sources
        "estimates_while_moving": estimates_while_moving})
    recorder.close()
    write_report(run_dir, report)
    try:
        from huskyloc.nav.plot import plot_route

        plot_route(run_dir / "route.png", recorder, occupancy, distance_tolerance_m=config.nav.distance_tolerance_m,
                   title=f"{Path(config.source or 'huskyloc').stem}: {source_name}, "
                         f"mean closest true {report['mean_closest_true_m']} m")
    except ImportError as exc:  # the [plot] extra is optional on a robot
        log.warning("nav.plot_skipped", error=str(exc))
    log.info("nav.report", path=str(run_dir / "report.json"), reached=report["reached"], visits=report["visits"],
             mean_closest_true_m=report["mean_closest_true_m"],
             mean_closest_estimated_m=report["mean_closest_estimated_m"])
    return report

