"""Recovery when lost through ``huskyloc nav`` (issue 14 §3): the daemon, the fused filter, the
navigator's turn in place, the report and the exit status.

The simulated cabin runs as fast as the CPU allows (every device simulated). The camera is a
stand-in: at 30 fps of the world's clock it paints the robot's true pose into the frame
(``helpers.onnx_models.paint_pose``), read back by a real ONNX file through the real localiser,
except during a *fault*: a run of frames showing random places, as a camera facing a scene the
network never saw (a moved wall, a blinding light) would give. Frames are counted as the
navigator reads them, so the fault hits the same estimates whatever the machine's speed.
Estimates are taken at rest only here (``nav.fused.track_while_moving: false``), so every
frame read is an estimate's or a recovery view's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.contracts import Camera
from drivers.types import Frame
from helpers.onnx_models import paint_pose, pose_code_model
from huskyloc.cli import main
from huskyloc.config import load_config
from huskyloc.errors import EXIT_SAFETY_STOP
from huskyloc.model_map import map_fingerprint
from huskyloc.model_meta import MapReference, ModelMetadata, PoseBounds
from huskyloc.preprocess import Preprocessing
from huskyloc.safety import load_map

CONFIG = "config/sim-cabin.yaml"
FPS = 30.0


class FaultyPoseCodeCamera(Camera):
    """Frames of the true pose on the world's clock; reads ``first`` .. ``first + count - 1``
    (1-based) show random places instead."""

    def __init__(self, world: Any, bounds: PoseBounds, first: int, count: int):
        super().__init__(clock=world.clock)
        self.world, self.bounds = world, bounds
        self.first, self.count = first, count
        self.reads = 0
        self._last_index = -1
        self._rng = np.random.default_rng(11)

    def _grab(self, timeout_s: float) -> Frame | None:
        period_s = 1.0 / FPS
        index = max(self._last_index + 1, math.ceil(self.clock.monotonic() / period_s - 1e-9))
        wait_s = index * period_s - self.clock.monotonic()
        if wait_s > timeout_s:
            self.clock.sleep(max(timeout_s, 0.0))
            return None
        self.clock.sleep(max(wait_s, 0.0))
        self._last_index = index
        self.reads += 1
        pose = self.world.ground_truth()
        x_m, y_m, yaw_rad = pose.x_m, pose.y_m, pose.yaw_rad
        if self.first <= self.reads < self.first + self.count:
            b = self.bounds
            x_m, y_m = self._rng.uniform(b.x_min, b.x_max), self._rng.uniform(b.y_min, b.y_max)
            yaw_rad = self._rng.uniform(-math.pi, math.pi)
        return Frame(paint_pose(x_m, y_m, yaw_rad, self.bounds), index * period_s, self.reads)

    def _close(self) -> None:
        pass


def _model(tmp_path: Path) -> tuple[Path, PoseBounds]:
    place = load_map(load_config(CONFIG), opens=["base"])  # the map nav will use: the sim world's
    assert place is not None
    occupancy = place.occupancy
    x0, y0, x1, y1 = occupancy.bounds()
    bounds = PoseBounds(x0, y0, x1, y1)
    meta = ModelMetadata(architecture="resnet18", preprocessing=Preprocessing(input_size=32), bounds=bounds,
                         dataset_name="pose-code", head="sincos",
                         maps=(MapReference(map_fingerprint(occupancy), "cabin", "pose-code"),))
    return pose_code_model(tmp_path / "code.onnx", meta), bounds


def _nav(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, first: int, count: int) -> tuple[int, dict[str, Any]]:
    import huskyloc.nav.daemon as daemon

    model, bounds = _model(tmp_path)
    route = tmp_path / "route.yaml"
    route.write_text("waypoints:\n  - {x_m: 1.2, y_m: 1.8, name: kitchen-west}\n")
    real_open = daemon.open_devices

    @contextmanager
    def with_camera(config: Any, **kwargs: Any) -> Iterator[Any]:
        with real_open(config, **kwargs) as devices:
            devices.camera.close()
            devices.camera = FaultyPoseCodeCamera(devices.world, bounds, first, count)
            yield devices

    monkeypatch.setattr(daemon, "open_devices", with_camera)
    code = main(["nav", "--config", CONFIG, "--set", "nav.pose_source=fused", "--set", f"localiser.model={model}",
                 "--set", "nav.fused.track_while_moving=false", "--waypoints", str(route),
                 "--report", str(tmp_path / "report"), "--log-level", "warning"])
    return code, json.loads((tmp_path / "report" / "report.json").read_text())


@pytest.mark.timeout(240)
def test_a_lost_filter_turns_in_place_and_recovers_from_the_views_consensus(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # 12 bad frames from the 6th: 6 or more rejected estimates in a row make the filter lost,
    # the rest spoil at most half of the first turn's 8 views
    code, report = _nav(tmp_path, monkeypatch, first=6, count=12)
    assert code == 0, report["stopped"]
    assert report["reached"] == 1 and report["waypoints"][0]["closest_true_m"] <= 0.5
    [recovery] = report["recoveries"]
    assert recovery["recovered"] and recovery["votes"] >= 4 and "disagreed" in recovery["reason"]


@pytest.mark.timeout(240)
def test_no_consensus_after_the_bounded_turns_is_exit_3_with_the_reason_in_the_report(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    code, report = _nav(tmp_path, monkeypatch, first=6, count=10**6)   # the scene never comes back
    assert code == EXIT_SAFETY_STOP
    assert report["stopped"].startswith("safety stop: lost (") and "no consensus after 2 turns" in report["stopped"]
    [recovery] = report["recoveries"]
    assert not recovery["recovered"] and recovery["attempts"] == 2 and recovery["views"] == 8
    assert report["reached"] == 0
