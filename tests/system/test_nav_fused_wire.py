"""``fused`` navigation through the real drivers (issue 14 §2): estimates while driving, on the
path a robot takes.

The simulated cabin runs in real time behind the fake A200 MCU on a pty (what ``huskyloc sim
devices`` runs) and the fake Marvelmind, with the real ``A200Base`` and ``MarvelmindBeacon``;
``huskyloc nav`` opens them from its config as on a robot. What stands in for hardware is the
camera: it paints the robot's true pose of each exposure into the frame's colour and delivers
the frame ``LATENCY_S`` later, stamped with its exposure time, as a USB camera's kernel stamps
do. The model is a real ONNX file (``helpers.onnx_models.pose_code_model``) that reads the
painted pose, so the real localiser, fused filter, planner and Algorithm 1 run on a pose they
can trust; a frame taken as "now" would put the robot ``0.3 m/s x LATENCY_S`` behind itself.

The route leaves the living room for the corridor through its door (y 8.5, x 5.0-6.3).
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from drivers.contracts import Camera
from drivers.sim.world import SimWorld
from drivers.types import Frame
from helpers.onnx_models import paint_pose, pose_code_model
from helpers.serial_cabin import serial_cabin
from huskyloc.cli import main
from huskyloc.model_map import map_fingerprint
from huskyloc.model_meta import MapReference, ModelMetadata, PoseBounds
from huskyloc.preprocess import Preprocessing

#: how long after its exposure a frame reaches the driver: a webcam's is 50-150 ms; this one
#: is slow enough that an estimate taken as "now" is 12 cm behind the robot at 0.3 m/s
LATENCY_S = 0.4
FPS = 30.0


class PoseCodeCamera(Camera):
    """The camera stand-in (module doc): 30 fps exposures of the true pose, each delivered
    ``LATENCY_S`` after it was taken, on the drivers' (wall) clock."""

    def __init__(self, world: SimWorld, offset_s: float, bounds: PoseBounds):
        super().__init__()
        self.world, self.offset_s, self.bounds = world, offset_s, bounds
        self._exposures: deque[tuple[float, Any]] = deque(maxlen=64)
        self._cond = threading.Condition()
        self._taken = -1.0
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._expose, name="pose-code-camera", daemon=True)
        self._thread.start()

    def _expose(self) -> None:
        while not self._stop.wait(1.0 / FPS):
            pose = self.world.ground_truth()
            with self._cond:
                self._exposures.append((pose.t_mono_s + self.offset_s, pose))
                self._cond.notify_all()

    def _deliverable(self) -> tuple[float, Any] | None:
        due = [e for e in self._exposures if e[0] > self._taken and e[0] <= time.monotonic() - LATENCY_S]
        return due[-1] if due else None

    def _grab(self, timeout_s: float) -> Frame | None:
        deadline_s = time.monotonic() + timeout_s
        with self._cond:
            while (newest := self._deliverable()) is None:
                remaining_s = deadline_s - time.monotonic()
                if remaining_s <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(min(remaining_s, 0.01))
            t_s, pose = newest
            self._taken = t_s
            self._seq += 1
        return Frame(paint_pose(pose.x_m, pose.y_m, pose.yaw_rad, self.bounds), t_s, self._seq)

    def _close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


@pytest.mark.timeout(240)
def test_fused_estimates_while_driving_through_a_door_over_the_serial_drivers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import huskyloc.nav.daemon as daemon

    route = tmp_path / "route.yaml"
    route.write_text("waypoints:\n  - {x_m: 5.6, y_m: 9.8, name: corridor}\n")
    with serial_cabin(tmp_path) as (sets, world, offset_s, occupancy):
        x0, y0, x1, y1 = occupancy.bounds()
        bounds = PoseBounds(x0, y0, x1, y1)
        meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32), bounds=bounds,
                             dataset_name="pose-code", head="sincos",
                             maps=(MapReference(map_fingerprint(occupancy), "cabin", "pose-code"),))
        model = pose_code_model(tmp_path / "code.onnx", meta)
        real_open = daemon.open_devices

        @contextmanager
        def with_camera(config: Any, **kwargs: Any) -> Iterator[Any]:
            with real_open(config, **{**kwargs, "camera": False}) as devices:
                devices.camera = PoseCodeCamera(world, offset_s, bounds)
                try:
                    yield devices
                finally:
                    devices.camera.close()

        monkeypatch.setattr(daemon, "open_devices", with_camera)
        code = main(["nav", *[item for s in sets for item in ("--set", s)], "--set", "nav.pose_source=fused",
                     "--set", f"localiser.model={model}", "--waypoints", str(route),
                     "--report", str(tmp_path / "report"), "--log-level", "warning"])
        report = json.loads((tmp_path / "report" / "report.json").read_text())
        assert code == 0, report["stopped"]
        assert report["reached"] == 1 and report["waypoints"][0]["closest_true_m"] <= 0.5
        # the door was passed on estimates taken while driving, each aligned with the odometry
        # at its exposure. Measured against the beacon's truth: 2.9-3.1 cm in three runs; with the
        # frames fused as if taken now (no alignment), 8.7 cm
        assert report["estimates_while_moving"] >= 20
        assert report["mean_estimate_error_m"] is not None and report["mean_estimate_error_m"] < 0.06
        assert report["recoveries"] == []
        assert world.robot.collisions == 0
