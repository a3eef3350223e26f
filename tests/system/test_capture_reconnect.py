"""The beacon's USB glitch during a random walk, through the real drivers (issue 10 §3).

The simulated cabin backs the fake A200 MCU and the fake Marvelmind on ptys, in this process
and in real time; ``huskyloc capture`` drives them through the real ``A200Base`` and
``MarvelmindBeacon`` (the camera replays a small recorded dataset). While the robot drives
straight the Marvelmind's pty is closed (unplugged):

- plugged back within ``beacon.reconnect_grace_s``: the robot stops and stays stopped, then
  the walk goes on to the end of its duration (exit 0, the outage in the summary);
- left out longer than the grace (2 s against a 4 s unplug): exit 3, stopped throughout.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from helpers.waiting import wait_until
from huskyloc.cli import main
from huskyloc.config import load_config


@pytest.fixture(scope="module")
def cabin(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("cabin")
    assert main(["sim", "map", "--world", "cabin", "--out", str(root / "map"), "--log-level", "warning"]) == 0
    assert main(["sim", "sample", "--world", "cabin", "--samples", "10", "--out", str(root / "replay"),
                 "--size", "64x48", "--log-level", "warning"]) == 0
    return root / "map" / "cabin.yaml", root / "replay"


def _unplug_while_driving(world: Any, marvelmind: Any, out_s: float, done: threading.Event,
                          seen: dict[str, Any]) -> None:
    robot, clock = world.robot, world.clock
    try:
        if not wait_until(lambda: (robot.linear_mps > 0.1 and abs(robot.angular_radps) < 0.05) or done.is_set(),
                          timeout_s=120.0) or done.is_set():
            raise AssertionError("the robot never drove a straight stretch")
        marvelmind.unplug()
        seen["unplugged_s"] = clock.monotonic()
        if not wait_until(lambda: robot.linear_mps == 0.0 and robot.angular_radps == 0.0, timeout_s=30.0):
            raise AssertionError("the robot did not stop after the beacon was unplugged")
        seen["stopped_after_s"] = clock.monotonic() - seen["unplugged_s"]
        speeds = seen.setdefault("speeds_while_out", [])
        while clock.monotonic() < seen["unplugged_s"] + out_s:  # the whole unplug, also after an exit
            speeds.append((robot.linear_mps, robot.angular_radps))
            time.sleep(0.02)
        marvelmind.replug()
    except BaseException as exc:  # reported by the test, not lost in a thread
        seen["error"] = exc


def _capture(tmp_path: Path, cabin: tuple[Path, Path], out_s: float, *extra: str,
             capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any], dict[str, Any]]:
    from drivers.sim.ptys import SimSerialDevices
    from huskyloc.simworld import open_sim_world

    cabin_map, replay = cabin
    links = tmp_path / "dev"
    config = load_config(None, ["sim.world=cabin", "sim.start=[3.5, 5.6, 0]"])
    seen: dict[str, Any] = {}
    done = threading.Event()
    with open_sim_world(config, realtime_factor=1.0) as world, SimSerialDevices(world, link_dir=links) as devices:
        thread = threading.Thread(target=_unplug_while_driving, args=(world, devices.marvelmind, out_s, done, seen),
                                  daemon=True)
        thread.start()
        sets = ["base.backend=a200", f"base.a200.url={links / 'husky'}", "beacon.backend=marvelmind",
                f"beacon.url={links / 'marvelmind'}", "camera.backend=replay", f"camera.replay_dataset={replay}",
                "camera.replay_loop=true", "camera.replay_speed=30", f"map.path={cabin_map}", "capture.seed=2", *extra]
        try:
            code = main(["capture", "--mode", "random-walk", "--duration", "14", "--out", str(tmp_path / "ds"),
                         "--log-level", "warning", *[a for s in sets for a in ("--set", s)]])
        finally:
            done.set()
            thread.join(timeout=30.0)
        robot = world.robot  # the base closed: zero on the wire, the robot brakes to a stop
        assert wait_until(lambda: robot.linear_mps == 0.0 and robot.angular_radps == 0.0, timeout_s=30.0)
    if "error" in seen:
        raise seen["error"]
    captured = capsys.readouterr()
    summary = yaml.safe_load(captured.out) if code == 0 else {}
    seen["stderr"] = captured.err
    print(f"\nbeacon unplugged {out_s} s: robot stopped {seen['stopped_after_s']:.2f} s after the unplug; "
          f"summary beacon_outages_s {summary.get('beacon_outages_s')}")
    return code, summary, seen


@pytest.mark.timeout(240)
def test_beacon_unplugged_and_replugged_mid_walk_goes_on(tmp_path: Path, cabin: tuple[Path, Path],
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    code, summary, seen = _capture(tmp_path, cabin, 2.0, capsys=capsys)
    assert code == 0
    assert summary["stop_reason"] == "duration" and len(summary["beacon_outages_s"]) == 1
    assert seen["speeds_while_out"] and all(s == (0.0, 0.0) for s in seen["speeds_while_out"])


@pytest.mark.timeout(240)
def test_beacon_unplugged_longer_than_the_grace_is_a_safety_stop(tmp_path: Path, cabin: tuple[Path, Path],
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    code, _, seen = _capture(tmp_path, cabin, 4.0, "beacon.reconnect_grace_s=2", capsys=capsys)
    assert code == 3
    assert "beacon link lost for" in seen["stderr"]
    assert seen["speeds_while_out"] and all(s == (0.0, 0.0) for s in seen["speeds_while_out"])
