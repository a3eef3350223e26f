"""Assemble a capture run from the config and the opened devices: the occupancy map
(:func:`huskyloc.safety.load_map`: ``map.path``, else the simulated world's own map), the
guard, the mode, the pose source and the dataset writer.
``with capture_session(config, devices, ...) as daemon:``.

:func:`preflight` checks, before any device opens, everything that does not need one: the map,
the output folder (not a file, not somebody else's folder, not a dataset of another place,
camera size or pose frame: :func:`~huskyloc.dataset.identity.check_target`) and the free disk
space (``capture.min_free_mb``)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np
import structlog

from huskyloc.beacon_pose import BeaconPoses
from huskyloc.capture.coverage import CoverageGrid
from huskyloc.capture.daemon import CaptureDaemon
from huskyloc.capture.modes import Motion, TeleopMotion, WalkMotion
from huskyloc.capture.types import CaptureLimits, CaptureParams
from huskyloc.capture.walker import RandomWalker, WalkParams
from huskyloc.config import Config
from huskyloc.dataset import DatasetWriter
from huskyloc.dataset.identity import DatasetIdentity, check_target
from huskyloc.devices import Devices
from huskyloc.errors import ConfigError
from huskyloc.fileio import require_free_bytes
from huskyloc.safety import DEVICE_KINDS, MapGuard, PlaceMap, load_map
from huskyloc.systemd import Notifier
from huskyloc.teleop.control import TeleopController
from huskyloc.teleop.inputs import TeleopInput, open_teleop_input
from huskyloc.view.hooks import start_capture_view

__all__ = ["MODES", "capture_identity", "capture_session", "check_free_space", "preflight"]

log = structlog.get_logger(__name__)

MODES = ("random-walk", "teleop")
Mode = Literal["random-walk", "teleop"]
MAP_DIR = "map"


def capture_identity(config: Config, capture_map: PlaceMap | None) -> DatasetIdentity:
    """What this run's samples are: place (the map's name: ``map.path``'s stem, else the sim
    world's), camera size and pose frame — what an existing dataset must match to be continued."""
    return DatasetIdentity(place=capture_map.name if capture_map is not None else None,
                           camera=(config.camera.width, config.camera.height), pose_frame=config.capture.pose_frame)


def check_free_space(config: Config, out_dir: str | Path) -> None:
    """:class:`DiskFullError` (exit 4) when the dataset's filesystem has less than
    ``capture.min_free_mb`` free: a capture would stop at once, after driving off."""
    floor_mb = config.capture.min_free_mb
    require_free_bytes(Path(out_dir), floor_mb * 1e6, f"capture.min_free_mb is {floor_mb}: "
                       "free disk space (or lower capture.min_free_mb) first")


def preflight(config: Config, mode: Mode, out_dir: str | Path | None = None) -> PlaceMap | None:
    """Check what can be checked before any device is opened: a random walk needs a map
    (``map.path``, or a simulated world that brings its own); a configured map must load; with
    ``out_dir``, the dataset folder (:func:`check_target`) and the free space."""
    if mode not in MODES:
        raise ConfigError("--mode", "", f"expected one of {', '.join(MODES)}, got {mode!r}")
    capture_map = load_map(config)
    if capture_map is None and mode == "random-walk":
        raise ConfigError(config.source or "<defaults>", "map.path",
                          "random-walk capture needs an occupancy map (map_server YAML)")
    if out_dir is not None:
        if str(out_dir) == "":
            raise ConfigError(config.source or "<defaults>", "capture.out_dir", "empty path")
        check_target(out_dir, capture_identity(config, capture_map))
        check_free_space(config, out_dir)
    return capture_map


def _map_file(capture_map: PlaceMap) -> str:
    return f"{MAP_DIR}/{capture_map.name}.yaml"


def _store_map(root: Path, capture_map: PlaceMap) -> None:
    """A copy of the map inside the dataset (``map/NAME.yaml``), so it stays self-describing."""
    if not (root / _map_file(capture_map)).exists():
        capture_map.occupancy.save(root / _map_file(capture_map))


def _manifest(config: Config, capture_map: PlaceMap | None, inflation_m: float,
              map_file: str | None) -> dict[str, Any]:
    cam = config.camera
    manifest: dict[str, Any] = {
        "camera": {"width": cam.width, "height": cam.height, "fps": cam.fps, "backend": cam.backend},
        "pose": {"heading_source": config.pose.heading_source, "frame": config.capture.pose_frame,
                 "camera_offset_m": list(config.pose.camera_offset_m),
                 "beacon_offset_m": list(config.pose.beacon_offset_m)},
        "config": config.as_dict(),
    }
    if capture_map is not None:
        x0, y0, x1, y1 = capture_map.occupancy.bounds()
        manifest["map"] = {"yaml": map_file, "source": capture_map.source,
                           "resolution_m": capture_map.occupancy.resolution_m,
                           "origin": list(capture_map.occupancy.origin), "inflation_m": inflation_m}
        manifest["bounds"] = {"x_min": x0, "y_min": y0, "x_max": x1, "y_max": y1}
    return manifest


def _walk(config: Config, guard: MapGuard, coverage: CoverageGrid) -> Motion:
    seed = config.capture.seed
    rng = np.random.default_rng(seed)
    params = WalkParams.from_config(config.capture, config.base.cmd_timeout_s)
    return WalkMotion(RandomWalker(guard, params, rng, coverage))


@contextmanager
def capture_session(config: Config, devices: Devices, *, mode: Mode, out_dir: str | Path,
                    limits: CaptureLimits, status_stream: TextIO | None = None,
                    teleop_input: TeleopInput | None = None, notifier: Notifier | None = None,
                    capture_map: PlaceMap | None = None) -> Iterator[CaptureDaemon]:
    """The daemon, ready to ``run()``; the teleop input and the pose source are closed after.
    ``capture_map``: the map :func:`preflight` loaded (else it is loaded here)."""
    source = config.source or "<defaults>"
    if devices.base is None or devices.camera is None or devices.beacon is None:
        raise ConfigError(source, "", "capture needs a base, a beacon and a camera")
    # a sim world's map only where the devices run in one (not stand-ins for hardware)
    capture_map = capture_map or load_map(config, opens=DEVICE_KINDS if devices.world is not None else ())
    if capture_map is None and mode == "random-walk":
        raise ConfigError(source, "map.path", "random-walk capture needs an occupancy map")
    inflation_m = config.capture.footprint_radius_m + config.map.inflation_margin_m
    guard = coverage = None
    if capture_map is not None:
        guard = MapGuard(capture_map.occupancy, inflation_m, accel_mps2=config.capture.accel_mps2,
                         reaction_s=config.base.cmd_timeout_s)
        coverage = CoverageGrid(guard.free_map, config.capture.coverage_cell_m, config.capture.coverage_yaw_bins)
    else:
        log.warning("capture.no_map", detail="teleop without a map: nothing keeps the robot out of obstacles")
    with ExitStack() as stack:
        if mode == "random-walk":
            assert guard is not None and coverage is not None
            motion = _walk(config, guard, coverage)
        else:
            teleop = teleop_input or open_teleop_input(config.capture.teleop, devices.clock)
            stack.callback(teleop.close)
            teleop.start()
            motion = TeleopMotion(teleop, TeleopController(config.capture.teleop), devices.base)
        pose_source = BeaconPoses(config.pose, beacon=devices.beacon, base=devices.base)
        stack.callback(pose_source.close)
        root = Path(out_dir)
        map_file = _map_file(capture_map) if capture_map is not None else None
        # the writer checks the folder again (identity, not somebody else's) before it writes
        writer = DatasetWriter(root, mode=mode, manifest=_manifest(config, capture_map, inflation_m, map_file),
                               jpeg_quality=config.capture.jpeg_quality, fsync=config.capture.fsync,
                               identity=capture_identity(config, capture_map),
                               min_free_bytes=config.capture.min_free_mb * 1_000_000)
        stack.callback(writer.close)  # the daemon closes it; this covers a failure before run()
        if capture_map is not None:
            _store_map(root, capture_map)
        # session-N.mcap beside the session's samples and the live view (docs/view.md)
        view = start_capture_view(config, root, writer.session, mode,
                                  occupancy=capture_map.occupancy if capture_map is not None else None,
                                  inflated=guard.free_map if guard is not None else None,
                                  clock=devices.clock.monotonic, base_status=devices.base.status)
        stack.callback(view.close)
        yield CaptureDaemon(CaptureParams.from_config(config), base=devices.base, camera=devices.camera,
                            pose_source=pose_source, motion=motion, writer=writer, clock=devices.clock, limits=limits,
                            guard=guard, coverage=coverage, status_stream=status_stream, notifier=notifier, view=view)
