"""Sim worlds that must keep up with the wall clock (issue 11): after a stall (SIGSTOP, a
loaded host) the physics catches up without recursing and the beacon keeps publishing;
``huskyloc sim devices`` ends with a non-zero status when one of its device threads dies; a
sim device opened beside a wall-clock one runs in real time whatever the config says."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.sim.devices import SimBeacon
from drivers.sim.spec import parse_world
from drivers.sim.world import SimWorld, WorldOptions, open_world
from helpers import WarpClock, wait_until

ROOM = {
    "name": "room",
    "outline": [[0, 0], [10, 0], [10, 6], [0, 6]],
    "robot": {"start": [2.0, 3.0, 0.0]},
}


@pytest.fixture
def thread_deaths(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Names of threads that died of an exception during the test."""
    died: list[str] = []
    monkeypatch.setattr(threading, "excepthook",
                        lambda args: died.append(f"{args.thread.name if args.thread else '?'}: {args.exc_type}"))
    return died


@pytest.fixture
def warped_world() -> Iterator[tuple[SimWorld, WarpClock]]:
    wall = WarpClock()
    world = open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=1.0, wall_clock=wall))
    yield world, wall
    world.close()


@pytest.mark.timeout(60)
def test_physics_and_beacon_survive_a_five_second_stall(warped_world: tuple[SimWorld, WarpClock],
                                                        thread_deaths: list[str]) -> None:
    world, wall = warped_world
    beacon = SimBeacon(world, rate_hz=16.0, latency_s=0.0, noise_m=0.0)
    assert wait_until(lambda: beacon.fixes_published >= 3, 20.0)
    # the process was stopped for 5 s: the clock jumps, the physics is 500 steps behind, and
    # every step's beacon measurement asks for the pose (pose_at -> sync) inside the step
    before = beacon.fixes_published
    wall.advance(5.0)
    assert wait_until(lambda: world.physics_time_s >= world.clock.monotonic() - 0.1, 20.0)
    assert thread_deaths == []
    assert any(t.name == "sim-physics" and t.is_alive() for t in threading.enumerate())
    assert beacon.fixes_published - before >= 5.0 * 16 - 2  # one fix per period of the stall
    fix = beacon.latest(1.0)
    assert fix is not None and fix.x_m == pytest.approx(2.0, abs=1e-6)
    beacon.close()


@pytest.mark.timeout(60)
def test_a_dead_device_thread_ends_sim_devices_with_status_1(monkeypatch: pytest.MonkeyPatch,
                                                             tmp_path: Path) -> None:
    from huskyloc.cli.sim_devices import run_sim_devices
    from huskyloc.config import load_config

    calls = {"n": 0}
    measure = SimBeacon._measure

    def failing_measure(self: SimBeacon, t_s: float) -> object:
        calls["n"] += 1
        if calls["n"] == 20:
            raise RuntimeError("injected beacon failure")
        return measure(self, t_s)

    monkeypatch.setattr(SimBeacon, "_measure", failing_measure)
    config = load_config(None, ["sim.world=cabin"])
    stop = threading.Event()
    status: list[int] = []
    hook_before = threading.excepthook
    runner = threading.Thread(target=lambda: status.append(run_sim_devices(config, link_dir=str(tmp_path),
                                                                           stop=stop)))
    runner.start()
    try:
        assert wait_until(lambda: bool(status), 30.0), "sim devices kept running without its thread"
    finally:
        stop.set()
        runner.join(timeout=20.0)
    assert status == [1]
    assert calls["n"] >= 20 and threading.excepthook is hook_before  # put back on the way out


def test_a_sim_camera_beside_a_serial_beacon_runs_in_real_time(tmp_path: Path) -> None:
    """The documented mixed setup (sim camera, serial drivers): a stepped clock raced ahead of
    the wall-clock drivers (397 s of sim time in 59 s)."""
    from huskyloc.config import load_config
    from huskyloc.devices import open_devices

    config = load_config(None, ["sim.realtime_factor=0", "beacon.backend=marvelmind",
                                f"beacon.url={tmp_path / 'not-plugged-in'}", "camera.backend=sim"])
    with open_devices(config, base=False) as devices:
        assert devices.world is not None and devices.clock.realtime_factor == 1.0
        assert not devices.world.clock.stepped
    all_sim = load_config(None, ["sim.realtime_factor=0"])
    with open_devices(all_sim, beacon=False, camera=False) as devices:
        assert devices.clock.stepped  # all sim: as fast as possible, as configured
