"""``huskyloc nav`` end to end in the simulated apartment (8 waypoints, config/sim-apartment.yaml).

- ``pose_source: beacon``: every waypoint is reached, the report and route log are written;
- a model trained in the test (tiny sim dataset, the real ``huskyloc sim sample`` and
  ``huskyloc train``): the daemon runs the loop with ``localiser`` and ``fused`` and reports;
- the safety paths: a silent beacon (stale pose) and a stalled loop (watchdog) stop the base
  and end with exit 3 and a report; SIGTERM under systemd's notify protocol stops cleanly.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from helpers import reap
from huskyloc.cli import main
from huskyloc.errors import EXIT_WAYPOINTS_MISSED

# torchvision must load before the first MuJoCo/EGL render in this process: importing it
# afterwards segfaults (triton's LLVM against Mesa llvmpipe's), so do it at collection; the
# [train] extra is optional (the trained-model tests then skip)
with contextlib.suppress(ImportError):
    import torchvision  # noqa: F401

REPO = Path(__file__).resolve().parents[2]
CONFIG = str(REPO / "config" / "sim-apartment.yaml")
LOOP = str(REPO / "config" / "waypoints" / "apartment-loop.yaml")
REPORT_KEYS = {"waypoints", "mean_closest_true_m", "mean_closest_estimated_m", "duration_s"}
WAYPOINT_KEYS = {"x_m", "y_m", "reached", "closest_true_m", "closest_estimated_m"}


def _nav(report: Path, *overrides: str) -> tuple[int, dict[str, Any]]:
    args = ["nav", "--config", CONFIG, "--waypoints", LOOP, "--report", str(report), "--log-level", "warning"]
    for item in overrides:
        args += ["--set", item]
    code = main(args)
    data = json.loads((report / "report.json").read_text())
    assert set(data) >= REPORT_KEYS
    assert all(set(w) >= WAYPOINT_KEYS for w in data["waypoints"])
    for name in ("route.csv", "estimates.csv", "estimated.tum", "true.tum", "estimates.tum", "route.png"):
        assert (report / name).is_file(), name
    return code, data


@pytest.mark.timeout(120)
def test_beacon_reaches_every_waypoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, report = _nav(tmp_path, "nav.pose_source=beacon")
    assert code == 0
    assert len(report["waypoints"]) == 8 and all(w["reached"] for w in report["waypoints"])
    # reached = estimated within T_d; the beacon is the truth up to 2 cm noise and its latency
    assert all(w["closest_true_m"] <= 0.55 for w in report["waypoints"])
    assert report["mean_closest_true_m"] is not None and report["duration_s"] > 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["reached"] == 8 and summary["pose_source"] == "beacon"
    tum = (tmp_path / "true.tum").read_text().splitlines()
    assert len(tum) > 100 and len(tum[0].split()) == 8
    _check_closest_approaches(tmp_path, report)


def _check_closest_approaches(run_dir: Path, report: dict[str, Any]) -> None:
    """The report's closest approaches, recomputed from the route log it wrote alongside."""
    def rows(name: str) -> list[dict[str, str]]:
        with (run_dir / name).open(newline="") as handle:
            return list(csv.DictReader(handle))

    estimates, ticks = rows("estimates.csv"), rows("route.csv")
    for i, w in enumerate(report["waypoints"]):
        def gap(r: dict[str, str], prefix: str, w: dict[str, Any] = w) -> float:
            return math.hypot(float(r[prefix + "x_m"]) - w["x_m"], float(r[prefix + "y_m"]) - w["y_m"])

        mine = [gap(r, "") for r in estimates if int(r["visit"]) == i]
        assert w["closest_estimated_m"] == pytest.approx(min(mine), abs=1e-3)
        # the true track: every beacon fix of the visit, a superset of the poses at the ticks
        at_ticks = [gap(r, "true_") for r in ticks if int(r["visit"]) == i and r["true_x_m"]]
        assert 0.0 < w["closest_true_m"] <= min(at_ticks) + 1e-3
    for key in ("closest_true_m", "closest_estimated_m"):
        mean = sum(w[key] for w in report["waypoints"]) / len(report["waypoints"])
        assert report[f"mean_{key}"] == pytest.approx(mean, abs=1e-3)


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A deliberately tiny model: the point is the pipeline, not its accuracy."""
    pytest.importorskip("torch")
    root = tmp_path_factory.mktemp("tiny-model")
    assert main(["sim", "sample", "--config", CONFIG, "--samples", "64", "--out", str(root / "ds"),
                 "--seed", "3", "--size", "160x120", "--log-level", "warning"]) == 0
    assert main(["train", str(root / "ds"), "--arch", "mobilenet_v2", "--width-mult", "0.35", "--input-size", "32",
                 "--max-iterations", "4", "--val-every", "4", "--batch-size", "8", "--out", str(root / "run"),
                 "--progress", "log", "--log-level", "warning"]) == 0
    model = root / "run" / "model.onnx"
    assert model.is_file()
    return model


# small steps and a short budget per waypoint: the tiny model is far off, so keep the robot
# in the open middle of the room while the loop runs through all 8 waypoints
TINY_BUDGET = ("nav.step_m=0.2", "nav.max_iterations=2", "nav.max_rotations=3", "nav.waypoint_timeout_s=60",
               "camera.width=160", "camera.height=120")


@pytest.mark.timeout(180)
@pytest.mark.parametrize("source", ["localiser", "fused"])
def test_trained_model_runs_the_loop_end_to_end(tiny_model: Path, tmp_path: Path, source: str) -> None:
    code, report = _nav(tmp_path, f"nav.pose_source={source}", f"localiser.model={tiny_model}", *TINY_BUDGET)
    # the tiny model gives waypoints up: the route still runs to its end, and says so (exit 5)
    assert code == (0 if report["reached"] == report["visits"] else EXIT_WAYPOINTS_MISSED), report["stopped"]
    assert len(report["waypoints"]) == 8 and report["stopped"] == ""
    assert report["pose_source"] == source and report["model"] == str(tiny_model)
    assert report["estimate_count"] >= 8 and report["mean_inference_s"] > 0
    # the beacon is logged as ground truth even though the localiser drives
    assert all(w["closest_true_m"] is not None for w in report["waypoints"])
    rows = (tmp_path / "estimates.csv").read_text().splitlines()
    assert rows[0].startswith("t_mono_s,visit,source") and f",{source}," in rows[1]


# -- safety paths -----------------------------------------------------------------------------
@contextmanager
def _spy_devices(monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, Any]]:
    """Keep a handle on the real devices the daemon opens (to inspect them afterwards)."""
    import huskyloc.nav.daemon as daemon

    seen: dict[str, Any] = {}
    real = daemon.open_devices

    @contextmanager
    def spying(*args: Any, **kwargs: Any) -> Iterator[Any]:
        with real(*args, **kwargs) as devices:
            seen["devices"] = devices
            yield devices

    monkeypatch.setattr(daemon, "open_devices", spying)
    yield seen


@pytest.mark.timeout(60)
def test_silent_beacon_stops_the_base_and_ends_in_a_safety_stop(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from huskyloc.nav.watchdog import SystemdListener

    original = SystemdListener.on_waypoint
    state: dict[str, Any] = {}

    def silence_after_first(self: SystemdListener, visit: int, waypoint: Any, event: str, t: float) -> None:
        original(self, visit, waypoint, event, t)
        if visit == 1 and event == "start":  # the beacon falls silent (unplugged) on the way to waypoint 2
            beacon = spy["devices"].beacon
            beacon.world.remove_step_listener(beacon._on_step)
            state["silenced_at"] = spy["devices"].world.robot.pose

    monkeypatch.setattr(SystemdListener, "on_waypoint", silence_after_first)
    with _spy_devices(monkeypatch) as spy:
        code, report = _nav(tmp_path, "nav.pose_source=beacon", "nav.pose_timeout_s=1.0")
    assert code == 3
    assert "no fresh pose from beacon" in report["stopped"]
    robot = spy["devices"].world.robot
    assert robot.linear_mps == 0.0 and robot.angular_radps == 0.0
    assert spy["devices"].base.current_command().is_zero
    assert report["waypoints"][0]["reached"] and not report["waypoints"][1]["reached"]


@pytest.mark.timeout(60)
def test_stalled_loop_is_caught_by_the_watchdog(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from huskyloc.nav.pose_sources import BeaconPoseSource

    calls = {"n": 0}
    original = BeaconPoseSource.estimate

    def stalling(self: BeaconPoseSource, not_before_s: float) -> Any:
        calls["n"] += 1
        if calls["n"] == 3:
            time.sleep(1.5)  # the control loop hangs (real time) mid-route
        return original(self, not_before_s)

    monkeypatch.setattr(BeaconPoseSource, "estimate", stalling)
    with _spy_devices(monkeypatch) as spy:
        code, report = _nav(tmp_path, "nav.pose_source=beacon", "nav.watchdog_s=0.5")
    assert code == 3
    assert "navigation loop stalled" in report["stopped"]
    base = spy["devices"].base
    assert base.estop_latched and base.estop_reason == "navigation loop stalled"
    assert base.current_command().is_zero


@pytest.mark.timeout(90)
def test_sigterm_under_systemd_notify(tmp_path: Path) -> None:
    """The Type=notify protocol: READY=1, WATCHDOG=1 and STATUS= while driving, then SIGTERM
    -> STOPPING=1, exit 0, a report that says it was stopped."""
    sock_path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(60.0)
    env = {**os.environ, "NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "2000000", "PYTHONPATH": str(REPO)}
    env.pop("WATCHDOG_PID", None)
    report_dir = tmp_path / "report"
    proc = subprocess.Popen(
        [sys.executable, "-m", "huskyloc", "nav", "--config", CONFIG, "--waypoints", LOOP, "--report",
         str(report_dir), "--set", "nav.pose_source=beacon", "--set", "sim.realtime_factor=1.0",
         "--log-level", "warning"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    messages: list[str] = []
    try:
        while not any(m.startswith("READY=1") for m in messages):
            messages.append(sock.recv(4096).decode())
        while not any(m.startswith("WATCHDOG=1") for m in messages):
            messages.append(sock.recv(4096).decode())
        while not any(m.startswith("STATUS=waypoint 1/8") for m in messages):  # driving (however slowly)
            messages.append(sock.recv(4096).decode())
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        sock.settimeout(0.5)
        try:
            while True:
                messages.append(sock.recv(4096).decode())
        except TimeoutError:
            pass
    finally:
        reap(proc)
        sock.close()
    assert proc.returncode == 0, err.decode()[-2000:]
    assert any(m.startswith("STATUS=waypoint 1/8") for m in messages)
    assert any(m.startswith("STOPPING=1") for m in messages)
    report = json.loads((report_dir / "report.json").read_text())
    assert report["stopped"] == "stop requested"
    assert json.loads(out.decode().strip().splitlines()[-1])["stopped"] == "stop requested"


@pytest.mark.timeout(120)
def test_loop_through_the_real_serial_drivers_and_wire_level_fakes(tmp_path: Path) -> None:
    """``huskyloc sim devices`` runs the fake A200 MCU and the fake Marvelmind on ptys (real
    time); the daemon drives them through the real Horizon and Marvelmind drivers. Two legs of
    the loop keep it short; the whole loop is the same command with the shipped waypoint file."""
    assert main(["sim", "map", "--config", CONFIG, "--out", str(tmp_path / "map"), "--log-level", "warning"]) == 0
    route = tmp_path / "two.yaml"
    route.write_text("waypoints:\n  - {x_m: 6.2, y_m: 3.4}\n  - {x_m: 6.3, y_m: 4.6}\n")
    links = tmp_path / "dev"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    log = (tmp_path / "fakes.log").open("w")
    fakes = subprocess.Popen([sys.executable, "-m", "huskyloc", "sim", "devices", "--config", CONFIG,
                              "--link-dir", str(links), "--log-level", "warning"],
                             env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        assert fakes.stdout is not None
        names = dict(fakes.stdout.readline().split() for _ in range(2))
        assert set(names) == {"husky-a200", "marvelmind"}
        report_dir = tmp_path / "report"
        code = main(["nav", "--config", CONFIG, "--waypoints", str(route), "--report", str(report_dir),
                     "--set", "nav.pose_source=beacon", "--set", "base.backend=a200",
                     "--set", f"base.a200.url={links / 'husky'}", "--set", "beacon.backend=marvelmind",
                     "--set", f"beacon.url={links / 'marvelmind'}",
                     "--set", f"map.path={tmp_path / 'map' / 'apartment.yaml'}", "--log-level", "warning"])
    finally:
        fakes.send_signal(signal.SIGTERM)
        try:
            fakes.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            fakes.kill()
            fakes.communicate()
        log.close()
    assert code == 0, (tmp_path / "fakes.log").read_text()[-2000:]
    report = json.loads((report_dir / "report.json").read_text())
    assert [w["reached"] for w in report["waypoints"]] == [True, True]
    assert all(w["closest_true_m"] <= 0.55 for w in report["waypoints"])


@pytest.mark.timeout(120)
def test_a_route_that_gives_a_waypoint_up_says_which_and_exits_5(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    # one 5 cm step per waypoint: the near waypoint is reached, the far one is given up
    route = tmp_path / "route.yaml"
    route.write_text("waypoints:\n  - {x_m: 4.3, y_m: 4.0, name: near}\n  - {x_m: 6.2, y_m: 3.4, name: far}\n")
    code = main(["nav", "--config", CONFIG, "--waypoints", str(route), "--report", str(tmp_path / "r"),
                 "--set", "nav.pose_source=beacon", "--set", "nav.step_m=0.05", "--set", "nav.max_iterations=1",
                 "--log-level", "warning"])
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert code == EXIT_WAYPOINTS_MISSED, report
    assert report["stopped"] == "" and report["visits"] == 2
    assert [w["reached"] for w in report["waypoints"]] == [True, False]
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["result"] == "reached 1 of 2 waypoints; missed: 1 far"


def test_a_waypoint_in_furniture_is_rejected_before_anything_moves(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    route = tmp_path / "bad.yaml"
    route.write_text("waypoints:\n  - {x_m: 4.1, y_m: 4.4}\n  - {x_m: 2.2, y_m: 2.4}\n")  # the dining table
    code = main(["nav", "--config", CONFIG, "--waypoints", str(route), "--report", str(tmp_path / "r"),
                 "--set", "nav.pose_source=beacon", "--log-level", "warning"])
    assert code == 2
    err = capsys.readouterr().err
    assert str(route) in err and "waypoints[1]" in err and "occupied" in err
    assert not (tmp_path / "r").exists()  # no route log: the robot never started


def test_not_ready_until_every_device_answers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # fixes delayed by 100 s: the beacon never answers within nav.ready_timeout_s, no READY, exit 1
    code = main(["nav", "--config", CONFIG, "--report", str(tmp_path / "r"), "--set", "nav.pose_source=beacon",
                 "--set", "sim.beacon_latency_s=100", "--set", "nav.ready_timeout_s=1.0", "--log-level", "warning"])
    assert code == 1
    assert "devices not ready" in capsys.readouterr().err and not (tmp_path / "r").exists()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_stop_signals_while_waiting_for_devices_exit_cleanly(tmp_path: Path, signum: signal.Signals) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "huskyloc", "nav", "--config", CONFIG, "--report", str(tmp_path / "r"),
         "--set", "nav.pose_source=beacon", "--set", "sim.beacon_latency_s=1000", "--set", "sim.realtime_factor=1",
         "--set", "nav.ready_timeout_s=120", "--log-level", "info"],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # wait until it is waiting for the beacon
            if "devices.opened" in line and "base" in line:
                break
        time.sleep(0.5)
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=20)
    finally:
        reap(proc)
    assert proc.returncode == 0
    assert "before the route started" in json.loads(out.strip().splitlines()[-1])["stopped"]
