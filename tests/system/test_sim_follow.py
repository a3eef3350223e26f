"""docs/simulation.md's mixed setup end to end (issue 11 §4): ``huskyloc sim devices`` in one
process, ``huskyloc capture`` with the real A200 and Marvelmind drivers over its ptys and a sim
camera that follows its pose link in another. The images must change as the robot drives and
show what poses.csv says: each is closer to a fresh render at its own recorded pose than to one
at any clearly different recorded pose, and the best-matching heading is within a few degrees
of the recorded one."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from drivers.sim.world import WorldOptions, open_world
from helpers import reap
from huskyloc.dataset import read_dataset

REPO = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT = 96, 72
SAMPLES = 8
#: heading error the chain beacon -> pty -> driver -> time association may leave (the sim's
#: beacon noise is off here); a sample 10 degrees or 10 cm from the next looks clearly different
YAW_TOLERANCE_DEG = 6.0
#: poses this far apart look clearly different at this size
FAR_M, FAR_DEG = 0.5, 20.0


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


@pytest.mark.timeout(240)
def test_capture_follows_sim_devices_pose(tmp_path: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    with tempfile.TemporaryDirectory(prefix="hlf-") as links:  # Unix socket paths stay < 108 bytes
        devices_child = subprocess.Popen(
            [sys.executable, "-m", "huskyloc", "sim", "devices", "--world", "cabin", "--link-dir", links,
             "--set", "sim.beacon_noise_m=0", "--set", "sim.heading_noise_deg=0"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
        try:
            assert devices_child.stdout is not None
            paths = dict(devices_child.stdout.readline().split() for _ in range(3))
            assert paths["pose"] == str(Path(links) / "pose")
            out = tmp_path / "ds"
            capture = subprocess.run(
                [sys.executable, "-m", "huskyloc", "capture", "--mode", "random-walk", "--samples", str(SAMPLES),
                 "--out", str(out), "--set", "base.backend=a200", "--set", f"base.a200.url={paths['husky-a200']}",
                 "--set", "beacon.backend=marvelmind", "--set", f"beacon.url={paths['marvelmind']}",
                 "--set", "camera.backend=sim", "--set", f"camera.sim_follow={paths['pose']}",
                 "--set", f"camera.width={WIDTH}", "--set", f"camera.height={HEIGHT}", "--set", "capture.seed=4"],
                cwd=REPO, capture_output=True, text=True, timeout=180, env=env)
            assert capture.returncode == 0, capture.stderr[-2000:]
            summary = yaml.safe_load(capture.stdout)
            assert summary["samples"] == SAMPLES and summary["stop_reason"] == "samples"
            devices_child.send_signal(signal.SIGTERM)
            assert devices_child.wait(timeout=30) == 0
        finally:
            reap(devices_child)

    dataset = read_dataset(out)
    rows = dataset.rows
    images = [cv2.imread(str(dataset.image_path(r))) for r in rows]
    assert len(rows) == SAMPLES and all(im is not None and im.shape == (HEIGHT, WIDTH, 3) for im in images)
    assert len({im.tobytes() for im in images}) == SAMPLES  # the view moves (it used to be frozen)
    with open_world(REPO / "config" / "worlds" / "cabin.yaml", WorldOptions(realtime_factor=0)) as world:
        def render(x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
            return world.render(x_m, y_m, yaw_rad, width=WIDTH, height=HEIGHT)

        at_recorded = [render(r.x_m, r.y_m, r.yaw_rad) for r in rows]
        compared = 0
        for i, (row, image) in enumerate(zip(rows, images, strict=True)):
            own = _diff(image, at_recorded[i])
            # driving straight, a sample 10-20 cm further on can look as close as the own pose
            # does (the beacon's error is a few cm), so only clearly different poses compete
            for j, other in enumerate(rows):
                far = math.hypot(other.x_m - row.x_m, other.y_m - row.y_m) > FAR_M or \
                    abs(math.remainder(other.yaw_rad - row.yaw_rad, 2 * math.pi)) > math.radians(FAR_DEG)
                if far:
                    assert own < _diff(image, at_recorded[j]), f"sample {i} looks more like sample {j}'s pose"
                    compared += 1
            offsets_deg = np.arange(-15.0, 15.01, 1.0)
            by_offset = [_diff(image, render(row.x_m, row.y_m, row.yaw_rad + math.radians(o))) for o in offsets_deg]
            best_deg = float(offsets_deg[int(np.argmin(by_offset))])
            assert abs(best_deg) <= YAW_TOLERANCE_DEG, f"sample {i}: the image looks {best_deg} deg off its pose"
        assert compared > 0  # the walk turned or drove far enough for the check to bite
