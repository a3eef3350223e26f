"""The daemons' hooks: NavView (a NavListener) and CaptureView turn the navigator's and the
capture loop's own values into recorded messages, read back with the ``mcap`` reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import structlog

from drivers.geometry import Pose2D
from drivers.types import BaseStatus, Frame, Odometry
from huskyloc.nav.types import PoseEstimate, TickSample, Waypoint
from huskyloc.occupancy import FREE, OccupancyMap
from huskyloc.view.hooks import CaptureView, NavView, open_view
from huskyloc.view.readback import read_recording
from huskyloc.view.settings import ViewSettings


class ScriptedTruth:
    """A ground truth that yields a new fix every other poll (as a 5 Hz beacon under a 10 Hz loop)."""

    def __init__(self) -> None:
        self.polls = 0

    def poll(self) -> Pose2D | None:
        self.polls += 1
        k = self.polls // 2
        return Pose2D(0.1 * k, 0.5, 0.0, 100.0 + 0.2 * k)


def test_nav_view_records_belief_odometry_new_truth_estimates_and_status(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    occupancy = OccupancyMap(grid=np.full((10, 10), FREE, np.int8), resolution_m=0.1)
    truth = ScriptedTruth()
    with open_view(ViewSettings(), verb="nav", mcap_path=path, primary_pose="belief", occupancy=occupancy,
                   inflated=occupancy, waypoints=[(0.5, 0.5, "kitchen")], tolerance_m=0.5) as pub:
        view = NavView(pub, truth=truth, base_status=lambda: BaseStatus(connected=True, battery_v=26.5))
        waypoint = Waypoint(0.5, 0.5, "kitchen")
        view.on_waypoint(0, waypoint, "start", 100.0)
        for i in range(10):
            t_s = 100.0 + 0.1 * i
            view.on_tick(TickSample(t_s, "drive", 0, Odometry(0.1 * i, 0.0, 0.0, t_s), 0.2, 0.0,
                                    Pose2D(0.1 * i, 0.4, 0.0, t_s)))
        view.on_estimate(0, PoseEstimate(Pose2D(0.45, 0.5, 0.1, 101.0), "localiser", inference_s=0.03), 0.05)
        view.on_waypoint(0, waypoint, "reached", 101.1)
        structlog.get_logger("huskyloc.test").info("nav.test_done")
    rec = read_recording(path)
    assert rec.count("/pose/belief") == rec.count("/pose/odometry") == 10
    assert rec.count("/pose/truth") == 6  # fixes k = 0..5, each once, though polled 10 times
    assert [m.fields["pose"]["position"]["x"] for m in rec.messages["/pose/estimate"]] == [0.45]
    status = [m.fields for m in rec.messages["/status"]]
    assert [s["state"] for s in status] == ["waypoint_start", *["drive"] * 10, "waypoint_reached"]
    assert status[-1]["distance_m"] == 0.05 and status[-1]["inference_s"] == 0.03
    assert status[5]["waypoint_name"] == "kitchen" and status[5]["base"]["battery_v"] == 26.5
    assert status[5]["distance_m"] == pytest.approx(((0.5 - 0.4) ** 2 + 0.1**2) ** 0.5)
    assert rec.count("/map") == rec.count("/map/inflated") == rec.count("/scene/route") == 1
    assert any(m.fields["message"] == "nav.test_done" for m in rec.messages["/log"])
    assert rec.metadata["huskyloc.run"] == {"verb": "nav", "primary_pose": "belief"}


def test_capture_view_records_frames_poses_samples_and_counts(tmp_path: Path) -> None:
    path = tmp_path / "session-0.mcap"
    with open_view(ViewSettings(camera_max_hz=100.0), verb="capture", mcap_path=path,
                   primary_pose="truth") as pub:
        view = CaptureView(pub, "random-walk")
        for i in range(5):
            t_s = 10.0 + 0.5 * i
            view.on_cycle(Frame(np.zeros((24, 32, 3), np.uint8), t_s, i), Pose2D(0.2 * i, 0.0, 0.0, t_s - 0.01),
                          None, t_s)
            view.on_sample(0.2 * i, 0.0, t_s)
            assert pub.flush()
    rec = read_recording(path)
    assert rec.count("/camera/image") == rec.count("/pose/truth") == 5
    assert rec.count("/pose/odometry") == 0
    assert [m.fields["samples"] for m in rec.messages["/status"]] == [0, 1, 2, 3, 4]
    assert rec.messages["/status"][0].fields["beacon_age_s"] == pytest.approx(0.01)
    assert rec.messages["/status"][0].fields["mode"] == "random-walk"
    spheres = [s for m in rec.messages["/scene/samples"] for e in m.fields["entities"] for s in e["spheres"]]
    assert len(spheres) == 5
