"""``huskyloc capture`` end to end in the simulated cabin: random and coverage walks, ground
truth, teleop from a FIFO speaking js_event, SIGTERM, SIGKILL at random moments, and the
same capture through the real A200 + Marvelmind drivers talking to ``huskyloc sim devices``.

Images are 64 x 48 and the world runs as fast as possible (``realtime_factor`` 0) except
where the wire-level fakes need real time; the FIFO operator acts at given *sim* times.
"""

from __future__ import annotations

import bisect
import itertools
import math
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

import huskyloc.devices
from drivers.clock import SYSTEM_CLOCK
from drivers.geometry import Pose2D
from helpers import reap
from huskyloc.capture.daemon import CaptureLimits
from huskyloc.capture.session import capture_session
from huskyloc.cli import main
from huskyloc.config import Config, load_config
from huskyloc.dataset import read_dataset
from huskyloc.dataset.check import check_dataset
from huskyloc.dataset.repairing import repair
from huskyloc.devices import Devices, open_devices
from huskyloc.occupancy import OccupancyMap
from huskyloc.teleop.codec import JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, JsEvent
from huskyloc.teleop.inputs import GamepadInput

REPO = Path(__file__).resolve().parents[2]
SMALL = ["--set", "camera.width=64", "--set", "camera.height=48"]
OPEN_SPOT = "sim.start=[3.5, 5.6, 0]"  # a free spot in the cabin with room ahead (+x)
#: problems one killed writer may leave: the sample in flight (and the session count it never wrote)
IN_FLIGHT = {"torn_row", "orphan_image", "tmp_file"}


def overrides(*extra: str) -> list[str]:
    return ["camera.width=64", "camera.height=48", "capture.seed=7", *extra]


def check_samples(root: Path) -> list[Pose2D]:
    """The dataset's invariants: spaced samples, all in the inflated free space, images there."""
    dataset = read_dataset(root)
    poses = [Pose2D(r.x_m, r.y_m, r.yaw_rad) for r in dataset.rows]
    for a, b in itertools.pairwise(poses):
        assert a.distance_to(b) >= 0.10 or a.turn_to(b) >= math.radians(10.0), (a, b)
    meta = dataset.manifest["map"]
    free = OccupancyMap.load(root / meta["yaml"]).inflate(meta["inflation_m"])
    assert meta["inflation_m"] == pytest.approx(0.7)  # footprint 0.6 + margin 0.1
    assert all(free.is_free(p.x_m, p.y_m) for p in poses)
    assert all(dataset.image_path(r).is_file() for r in dataset.rows)
    return poses


@pytest.mark.timeout(120)
def test_random_walk_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    assert main(["capture", "--mode", "random-walk", "--samples", "60", "--out", str(out), *SMALL,
                 "--set", "capture.seed=3"]) == 0
    summary = yaml.safe_load(capsys.readouterr().out)
    assert summary["samples"] == 60 and summary["stop_reason"] == "samples" and summary["collisions"] == 0
    assert len(check_samples(out)) == 60
    image = read_dataset(out).load_image(read_dataset(out).rows[0])
    assert image.shape == (48, 64, 3)
    assert main(["dataset", "check", str(out)]) == 0


@pytest.mark.timeout(120)
def test_coverage_walk_agrees_with_ground_truth(tmp_path: Path) -> None:
    config = load_config(None, overrides("capture.walk=coverage"))
    truth: list[tuple[float, float, float, float]] = []
    with open_devices(config) as devices:
        world = devices.world

        def record(t_s: float) -> None:
            pose = world.robot.pose
            truth.append((pose.t_mono_s, pose.x_m, pose.y_m, pose.yaw_rad))

        world.add_step_listener(record)
        with capture_session(config, devices, mode="random-walk", out_dir=tmp_path / "ds",
                             limits=CaptureLimits(samples=80)) as daemon:
            stats = daemon.run()
    assert stats.samples == 80 and stats.coverage is not None and stats.coverage > 0
    check_samples(tmp_path / "ds")
    times = [t for t, *_ in truth]
    position_errors, yaw_errors = [], []
    for row in read_dataset(tmp_path / "ds").rows:
        i = bisect.bisect_left(times, row.t_mono_s)
        (t0, x0, y0, a0), (t1, x1, y1, a1) = truth[i - 1], truth[i]
        f = (row.t_mono_s - t0) / (t1 - t0)
        x, y = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        yaw = a0 + f * math.remainder(a1 - a0, 2 * math.pi)
        position_errors.append(math.hypot(row.x_m - x, row.y_m - y))
        yaw_errors.append(abs(math.remainder(row.yaw_rad - yaw, 2 * math.pi)))
    sim, cap = config.sim, config.capture
    # the sim stamps a fix at its arrival (latency after the measurement): a lag of up to
    # latency x speed comes on top of the noise
    lag_m, lag_rad = sim.beacon_latency_s * cap.linear_mps, sim.beacon_latency_s * cap.angular_radps
    noise_rad = math.radians(sim.heading_noise_deg)
    assert np.mean(position_errors) <= sim.beacon_noise_m * math.sqrt(math.pi / 2) + lag_m
    assert max(position_errors) <= 4 * sim.beacon_noise_m + lag_m
    assert np.mean(yaw_errors) <= noise_rad * math.sqrt(2 / math.pi) + lag_rad
    assert max(yaw_errors) <= 4 * noise_rad + lag_rad


class Operator:
    """Presses and releases a gamepad at given *sim* times by writing js_event structs into the
    FIFO the capture's joystick reader has open. Each step waits (sim time frozen: this runs
    inside the physics step) until the real reader has seen it, so the test's timing is
    exact in sim time however loaded the machine is."""

    def __init__(self, fifo: Path, pad: GamepadInput, script: list[tuple[float, str]]):
        self.fifo, self.pad, self.script = fifo, pad, list(script)
        self.fd: int | None = None
        self.marks: dict[str, float] = {}

    def _wait(self, condition: Any) -> None:
        deadline = time.monotonic() + 10
        while not condition(self.pad.state()):
            assert time.monotonic() < deadline, "the joystick reader never saw it"
            time.sleep(0.002)

    def _open(self) -> int:
        deadline = time.monotonic() + 10
        while True:
            try:
                return os.open(self.fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:  # ENXIO until the reader has the FIFO open
                assert time.monotonic() < deadline
                time.sleep(0.002)

    def __call__(self, t_s: float) -> None:
        if not self.script or t_s < self.script[0][0]:
            return
        _, action = self.script.pop(0)
        self.marks[action] = t_s
        if action == "press":  # what the kernel sends on open, then stick forward + LB
            self.fd = self.fd if self.fd is not None else self._open()
            os.write(self.fd, b"".join(e.pack() for e in (
                JsEvent(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, 4), JsEvent(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 1),
                JsEvent(1, -32767, JS_EVENT_AXIS, 1), JsEvent(2, 1, JS_EVENT_BUTTON, 4))))
            self._wait(lambda s: s.deadman and s.linear > 0.9)
        elif action == "release":  # the stick stays forward: only the dead-man goes
            assert self.fd is not None
            os.write(self.fd, JsEvent(3, 0, JS_EVENT_BUTTON, 4).pack())
            self._wait(lambda s: not s.deadman and s.linear > 0.9)
        elif action == "again":
            assert self.fd is not None
            os.write(self.fd, JsEvent(4, 1, JS_EVENT_BUTTON, 4).pack())
            self._wait(lambda s: s.deadman)
        elif action == "lost":  # the gamepad goes away while held
            assert self.fd is not None
            os.close(self.fd)
            self.fd = None
            self._wait(lambda s: not s.connected)


@pytest.mark.timeout(120)
def test_teleop_from_a_fifo_joystick(tmp_path: Path) -> None:
    fifo = tmp_path / "js0"
    os.mkfifo(fifo)
    config = load_config(None, overrides(OPEN_SPOT, f"capture.teleop.device={fifo}",
                                         "capture.teleop.reopen_interval_s=0.05"))
    wire: list[tuple[float, float, float]] = []  # (t, commanded linear, actual linear)
    pad = GamepadInput(config.capture.teleop, SYSTEM_CLOCK)
    operator = Operator(fifo, pad, [(0.5, "press"), (2.5, "release"), (4.0, "again"), (5.0, "lost")])
    with open_devices(config) as devices:
        base, world = devices.base, devices.world
        assert base is not None
        world.add_step_listener(lambda t: wire.append((t, base.current_command().linear_mps, world.robot.linear_mps)))
        world.add_step_listener(operator)
        with capture_session(config, devices, mode="teleop", out_dir=tmp_path / "ds",
                             limits=CaptureLimits(duration_s=6.0), teleop_input=pad) as daemon:
            stats = daemon.run()
    marks = operator.marks
    assert set(marks) == {"press", "release", "again", "lost"}
    frame_s = 1.0 / config.camera.fps + 0.011  # the next frame, plus a physics step
    assert any(c > 0.39 for t, c, _ in wire if marks["press"] + frame_s < t < marks["release"])
    stopped = [(c, v) for t, c, v in wire if marks["release"] + frame_s < t < marks["again"]]
    assert stopped and all(c == 0.0 for c, _ in stopped)  # dead-man released: zero at the next frame
    assert [v for t, _, v in wire if marks["release"] + 0.6 < t < marks["again"]][-1] == 0.0  # at rest
    assert any(c > 0.39 for t, c, _ in wire if marks["again"] + frame_s < t < marks["lost"])
    assert all(c == 0.0 for t, c, _ in wire if t > marks["lost"] + frame_s)  # gamepad lost: zero
    rows = read_dataset(tmp_path / "ds").rows
    assert stats.samples == len(rows) >= 10
    assert not [r for r in rows if marks["release"] + 0.7 < r.t_mono_s < marks["again"]]  # it stood still
    check_samples(tmp_path / "ds")


@contextmanager
def spy_devices(config: Config, **kwargs: Any) -> Iterator[Devices]:
    """open_devices, and what the base does after the daemon returned."""
    with open_devices(config, **kwargs) as devices:
        SEEN.append(devices)
        yield devices
        assert devices.base is not None
        END.append(devices.base.current_command().linear_mps)
        devices.clock.sleep(0.6)  # let the sim run on: the robot must come to rest
        END.append(devices.world.robot.linear_mps)


SEEN: list[Devices] = []
END: list[float] = []


@pytest.mark.timeout(120)
def test_sigterm_mid_capture_zeroes_the_base(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    SEEN.clear()
    END.clear()
    monkeypatch.setattr(huskyloc.devices, "open_devices", spy_devices)
    sent: list[float] = []

    def kill_at(t_s: float) -> None:
        if t_s >= 4.0 and not sent:
            sent.append(t_s)
            os.kill(os.getpid(), signal.SIGTERM)

    original = huskyloc.devices.Devices.__init__

    def hooked(self: Devices, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)
        if self.world is not None:
            self.world.add_step_listener(kill_at)

    monkeypatch.setattr(huskyloc.devices.Devices, "__init__", hooked)
    out = tmp_path / "ds"
    assert main(["capture", "--mode", "random-walk", "--out", str(out), *SMALL]) == 0
    summary = yaml.safe_load(capsys.readouterr().out)
    assert sent and summary["stop_reason"] == "SIGTERM" and summary["samples"] > 5
    assert END == [0.0, 0.0]  # commanded zero at exit, and the robot at rest
    assert check_dataset(out).consistent
    assert len(read_dataset(out).rows) == summary["samples"]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored


def capture_child(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "huskyloc", "capture", "--mode", "random-walk",
                             "--out", str(out), *SMALL, *extra], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env={**os.environ, "MUJOCO_GL": "egl"})


def rows_in(out: Path) -> int:
    try:
        return max(0, (out / "poses.csv").read_bytes().count(b"\n") - 1)
    except OSError:
        return 0


def wait_rows(child: subprocess.Popen[str], out: Path, count: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while rows_in(out) < count:
        assert child.poll() is None, "capture ended early"
        assert time.monotonic() < deadline, "no rows"
        time.sleep(0.005)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_stop_signals_stop_a_child_process_gracefully(tmp_path: Path, signum: signal.Signals) -> None:
    out = tmp_path / "ds"
    child = capture_child(out)
    try:
        wait_rows(child, out, 10)
        child.send_signal(signum)
        stdout, _ = child.communicate(timeout=30)
    finally:
        reap(child)
    assert child.returncode == 0
    summary = yaml.safe_load(stdout)
    assert summary["stop_reason"] == signum.name
    assert check_dataset(out).consistent and len(read_dataset(out).rows) == summary["samples"] >= 10


@pytest.mark.timeout(240)
def test_sigkill_at_random_moments_loses_at_most_the_sample_in_flight(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    rng = random.Random(20240611)
    for kill in range(10):
        before = rows_in(out)
        child = capture_child(out, "--set", f"capture.seed={kill}")
        try:
            wait_rows(child, out, before + rng.randint(1, 6))
            time.sleep(rng.uniform(0.0, 0.15))
            seen = rows_in(out)
            child.send_signal(signal.SIGKILL)
            child.communicate(timeout=30)
        finally:
            reap(child)
        report = check_dataset(out)
        sample_problems = [p for p in report.problems if p.kind != "manifest"]
        assert len(sample_problems) <= 1, f"kill {kill}: {[str(p) for p in sample_problems]}"
        assert {p.kind for p in sample_problems} <= IN_FLIGHT
        assert len(report.good) >= seen  # every row that was there stays there
        repair(out)
        assert check_dataset(out).consistent
        dataset = read_dataset(out)
        assert all(dataset.image_path(r).is_file() for r in dataset.rows)
    assert main(["dataset", "check", str(out)]) == 0
    dataset = read_dataset(out)
    assert len({r.session for r in dataset.rows}) >= 9
    assert [r.index for r in dataset.rows] == sorted({r.index for r in dataset.rows})  # no index reused


@pytest.mark.timeout(180)
def test_capture_through_the_real_serial_drivers(tmp_path: Path) -> None:
    """The A200 (Horizon over a pty) and Marvelmind drivers against ``huskyloc sim devices``;
    the camera replays a small recorded dataset at 30 fps (no camera crosses a pty)."""
    assert main(["sim", "map", "--world", "cabin", "--out", str(tmp_path / "map")]) == 0
    assert main(["sim", "sample", "--world", "cabin", "--samples", "10", "--out", str(tmp_path / "replay"),
                 "--size", "64x48"]) == 0
    devices_child = subprocess.Popen([sys.executable, "-m", "huskyloc", "sim", "devices", "--world", "cabin",
                                      "--link-dir", str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    try:
        assert devices_child.stdout is not None
        paths = dict(devices_child.stdout.readline().split() for _ in range(2))
        out = tmp_path / "ds"
        capture = subprocess.run(
            [sys.executable, "-m", "huskyloc", "capture", "--mode", "random-walk", "--samples", "15",
             "--out", str(out), "--set", "base.backend=a200", "--set", f"base.a200.url={paths['husky-a200']}",
             "--set", "beacon.backend=marvelmind", "--set", f"beacon.url={paths['marvelmind']}",
             "--set", "camera.backend=replay", "--set", f"camera.replay_dataset={tmp_path / 'replay'}",
             "--set", "camera.replay_loop=true", "--set", "camera.replay_speed=30",
             "--set", f"map.path={tmp_path / 'map' / 'cabin.yaml'}", "--set", "capture.seed=2"],
            cwd=REPO, capture_output=True, text=True, timeout=120, env={**os.environ, "MUJOCO_GL": "egl"})
        assert capture.returncode == 0, capture.stderr[-2000:]
        summary = yaml.safe_load(capture.stdout)
        assert summary["samples"] == 15 and summary["stop_reason"] == "samples"
        assert '"backend": "a200"' in capture.stderr and '"event": "beacon.connected"' in capture.stderr
        poses = check_samples(out)
        assert max(p.distance_to(poses[0]) for p in poses) > 0.3  # it drove, through the wire
        devices_child.send_signal(signal.SIGTERM)
        assert devices_child.wait(timeout=20) == 0
    finally:
        reap(devices_child)
