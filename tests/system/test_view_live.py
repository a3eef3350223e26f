"""The live view with a client nobody here wrote against the SDK's server: the ``websockets``
package speaking the Foxglove WebSocket protocol (huskyloc.view.readback.collect_live) connects
to a process that publishes through ViewPublisher, receives the advertised channels, subscribes
and decodes at least one message of every channel. Binds to 127.0.0.1 only."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from helpers import reap
from helpers.processes import view_url_from
from huskyloc.view.publisher import TOPICS
from huskyloc.view.readback import collect_live

REPO = Path(__file__).resolve().parents[2]

#: a stand-in daemon: every channel, ticking until its stdin closes
PUBLISHER = r"""
import sys, threading, time
import numpy as np
import structlog
from huskyloc.logging import configure_logging
from huskyloc.occupancy import OccupancyMap
from huskyloc.view import ViewPublisher, ViewSettings, forward_logs

configure_logging("info", json=True)
log = structlog.get_logger("huskyloc.test")
pub = ViewPublisher(ViewSettings(enabled=True, host="127.0.0.1", port=0, record=False), verb="test")
grid = np.zeros((20, 30), np.int8)
grid[0, :] = 100
occupancy = OccupancyMap(grid=grid, resolution_m=0.1, origin=(-1.0, -1.0, 0.0))
pub.occupancy(occupancy, occupancy.inflate(0.2))
pub.route([(0.0, 0.0, "a"), (1.0, 1.0, "b")], 0.5)
pub.planned_path([(0.0, 0.0), (1.0, 1.0)])
print(pub.port, flush=True)
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
with forward_logs(pub):
    i = 0
    while not stop.is_set():
        t = time.monotonic()
        for kind in ("estimate", "belief", "truth", "odometry"):
            pub.pose(kind, 0.01 * i, 0.0, 0.0, t)
        pub.camera(np.full((48, 64, 3), i % 255, np.uint8), t)
        pub.sample(0.01 * i, 0.1, t)
        pub.status(t, state="drive", waypoint=0, distance_m=1.0)
        if i % 10 == 0:
            log.info("test.tick", i=i)
        i += 1
        time.sleep(0.02)
pub.close()
"""


@pytest.mark.timeout(120)
def test_an_independent_client_receives_and_decodes_every_channel() -> None:
    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER], cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        port = int(proc.stdout.readline())
        session = collect_live(f"ws://127.0.0.1:{port}", timeout_s=60.0, want_topics=set(TOPICS))
        assert session.subprotocol == "foxglove.sdk.v1"
        assert session.server_info["name"] == "huskyloc test"
        assert set(session.channels) == set(TOPICS)
        assert session.missing() == set()
        pose = session.messages["/pose/estimate"][0].fields
        assert pose["frame_id"] == "map" and "position" in pose["pose"]
        # latched: the map and the route were published before the client came, and still arrive
        assert session.messages["/map"][0].fields["column_count"] == 30
        assert session.messages["/scene/route"][0].fields["entities"][0]["id"] == "waypoints"
        assert session.messages["/status"][0].fields["state"] == "drive"
        assert session.messages["/camera/image"][0].fields["format"] == "jpeg"
        assert any(m.fields["message"].startswith("test.tick") for m in session.messages["/log"])
    finally:
        if proc.stdin is not None:
            proc.stdin.close()
        try:
            proc.wait(timeout=30)
        finally:
            reap(proc)
    assert proc.returncode == 0


@pytest.mark.timeout(120)
def test_sim_devices_serves_the_true_pose_and_the_map_live() -> None:
    import os
    import signal

    proc = subprocess.Popen([sys.executable, "-m", "huskyloc", "sim", "devices", "--world", "cabin",
                             "--view", "127.0.0.1:0", "--log-level", "info"], cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    try:
        url = view_url_from(proc, lines)
        session = collect_live(url, timeout_s=60.0, want_topics={"/pose/truth", "/map", "/status", "/tf"})
        assert session.server_info["name"] == "huskyloc sim devices"
        assert not {"/pose/truth", "/map", "/status", "/tf"} - {t for t, m in session.messages.items() if m}
        assert session.messages["/status"][0].fields["verb"] == "sim devices"
        assert "/scene/samples" not in session.channels  # only what this verb publishes is advertised
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        reap(proc)
    assert proc.returncode == 0
