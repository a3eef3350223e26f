"""A USB glitch mid-route, through the real drivers and the wire-level fakes (issue 10 §3).

The simulated apartment backs the fake A200 MCU (pty) or the fake Lynx nodes (python-can
``virtual``) and the fake Marvelmind (pty), all in this process and in real time; ``huskyloc
nav`` drives them through the real ``A200Base``/``A300Base`` and ``MarvelmindBeacon``.
Mid-step (the robot driving straight) the base is unplugged — the A200's pty closed, the
Lynx nodes' traffic stopped — and:

- plugged back within ``base.reconnect_grace_s``: the robot stops and stays stopped, then
  resumes the waypoint and finishes the route (exit 0, the outage in the report);
- left out longer than the grace (2 s here, so the test does not take 20 s): exit 3, the
  robot stopped throughout.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from helpers.waiting import wait_until
from huskyloc.cli import main
from huskyloc.config import load_config

REPO = Path(__file__).resolve().parents[2]
CONFIG = str(REPO / "config" / "sim-apartment.yaml")
# two legs in the open middle of the apartment (as test_nav_sim's wire-level test)
ROUTE = "waypoints:\n  - {x_m: 6.2, y_m: 3.4}\n  - {x_m: 6.3, y_m: 4.6}\n"


@pytest.fixture(scope="module")
def apartment_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("map")
    assert main(["sim", "map", "--config", CONFIG, "--out", str(out), "--log-level", "warning"]) == 0
    return out / "apartment.yaml"


@dataclass
class Glitch:
    """What the unplugging thread saw (world clock seconds)."""

    unplugged_s: float | None = None
    stopped_s: float | None = None
    replugged_s: float | None = None
    resumed_s: float | None = None
    #: the robot's commanded body speed, sampled between the stop and the replug
    speeds_while_out: list[tuple[float, float]] = field(default_factory=list)
    error: BaseException | None = None


@contextlib.contextmanager
def _world(config_overrides: list[str]) -> Iterator[Any]:
    from huskyloc.simworld import open_sim_world

    config = load_config(CONFIG, ["sim.realtime_factor=1", *config_overrides])
    with open_sim_world(config, realtime_factor=1.0) as world:
        yield world


def _driving_straight(world: Any) -> bool:
    robot = world.robot
    return robot.linear_mps > 0.1 and abs(robot.angular_radps) < 0.05


def _glitch(world: Any, unplug: Callable[[], None], replug: Callable[[], None], out_s: float | None,
            done: threading.Event, glitch: Glitch) -> None:
    """Unplug on the first straight step; replug after ``out_s`` (None: never)."""
    clock = world.clock
    try:
        if not wait_until(lambda: _driving_straight(world) or done.is_set(), timeout_s=120.0):
            raise AssertionError("the robot never drove a straight step")
        if done.is_set():
            return
        unplug()
        glitch.unplugged_s = clock.monotonic()
        robot = world.robot
        if not wait_until(lambda: robot.linear_mps == 0.0 and robot.angular_radps == 0.0, timeout_s=30.0):
            raise AssertionError("the robot did not stop after the unplug")
        glitch.stopped_s = clock.monotonic()
        # the whole unplug, also after nav has given up: the robot must stay stopped throughout
        end_s = None if out_s is None else glitch.unplugged_s + out_s
        while (end_s is None and not done.is_set()) or (end_s is not None and clock.monotonic() < end_s):
            glitch.speeds_while_out.append((robot.linear_mps, robot.angular_radps))
            time.sleep(0.02)
        if out_s is None:
            return
        replug()
        glitch.replugged_s = clock.monotonic()
        if done.is_set():
            return  # nav already ended: nothing to resume
        if wait_until(lambda: robot.linear_mps != 0.0 or robot.angular_radps != 0.0 or done.is_set(), 60.0):
            glitch.resumed_s = None if done.is_set() else clock.monotonic()
    except BaseException as exc:  # reported by the test, not lost in a thread
        glitch.error = exc


def _run_nav(world: Any, unplug: Callable[[], None], replug: Callable[[], None], out_s: float | None,
             args: list[str], report: Path) -> tuple[int, dict[str, Any], Glitch]:
    glitch, done = Glitch(), threading.Event()
    thread = threading.Thread(target=_glitch, args=(world, unplug, replug, out_s, done, glitch), daemon=True)
    thread.start()
    try:
        code = main(["nav", "--config", CONFIG, "--report", str(report), "--set", "nav.pose_source=beacon",
                     "--log-level", "warning", *args])
    finally:
        done.set()
        thread.join(timeout=30.0)
    if glitch.error is not None:
        raise glitch.error
    return code, json.loads((report / "report.json").read_text()), glitch


def _a200_args(tmp_path: Path, links: Path, apartment_map: Path, *extra: str) -> list[str]:
    route = tmp_path / "route.yaml"
    route.write_text(ROUTE)
    sets = ["base.backend=a200", f"base.a200.url={links / 'husky'}", "beacon.backend=marvelmind",
            f"beacon.url={links / 'marvelmind'}", f"map.path={apartment_map}", *extra]
    return ["--waypoints", str(route), *[a for s in sets for a in ("--set", s)]]


def _report_glitch(name: str, glitch: Glitch, report: dict[str, Any]) -> None:
    def since(t: float | None) -> str:
        return "-" if t is None or glitch.unplugged_s is None else f"{t - glitch.unplugged_s:.2f}"

    # the reconnect timings (pytest -s shows them): seconds after the unplug, world clock
    print(f"\n{name}: stopped {since(glitch.stopped_s)} s after the unplug, replugged at "
          f"{since(glitch.replugged_s)} s, moving again at {since(glitch.resumed_s)} s; "
          f"report base_outages_s {report.get('base_outages_s')}")


@pytest.mark.timeout(240)
def test_a200_unplugged_mid_step_and_replugged_resumes_the_route(tmp_path: Path, apartment_map: Path) -> None:
    from drivers.sim.ptys import SimSerialDevices

    links = tmp_path / "dev"
    with _world([]) as world, SimSerialDevices(world, link_dir=links) as devices:
        code, report, glitch = _run_nav(world, devices.mcu.unplug, devices.mcu.replug, 2.0,
                                        _a200_args(tmp_path, links, apartment_map), tmp_path / "report")
    _report_glitch("a200 replug", glitch, report)
    assert code == 0, report["stopped"]
    assert [w["reached"] for w in report["waypoints"]] == [True, True]
    assert len(report["base_outages_s"]) == 1  # lost once, came back once
    assert glitch.speeds_while_out and all(s == (0.0, 0.0) for s in glitch.speeds_while_out)
    assert glitch.resumed_s is not None  # it drove on after the replug


@pytest.mark.timeout(240)
def test_a200_unplugged_longer_than_the_grace_is_a_safety_stop(tmp_path: Path, apartment_map: Path) -> None:
    from drivers.sim.ptys import SimSerialDevices

    links = tmp_path / "dev"
    with _world([]) as world, SimSerialDevices(world, link_dir=links) as devices:
        # grace 2 s against a 4 s unplug: the 10 s default against a 20 s one, in a fifth of the time
        code, report, glitch = _run_nav(world, devices.mcu.unplug, devices.mcu.replug, 4.0,
                                        _a200_args(tmp_path, links, apartment_map, "base.reconnect_grace_s=2"),
                                        tmp_path / "report")
        robot = world.robot
        assert robot.linear_mps == 0.0 and robot.angular_radps == 0.0
    _report_glitch("a200 long unplug", glitch, report)
    assert code == 3
    assert "base link lost for" in report["stopped"] and "reconnect grace (2 s)" in report["stopped"]
    assert report["base_outages_s"] == []
    assert glitch.speeds_while_out and all(s == (0.0, 0.0) for s in glitch.speeds_while_out)
    assert not report["waypoints"][0]["reached"] or not report["waypoints"][-1]["reached"]


@pytest.mark.timeout(240)
@pytest.mark.parametrize("out_s, grace", [(2.0, None), (4.0, "2")], ids=["replug", "longer-than-grace"])
def test_a300_nodes_silent_mid_step(tmp_path: Path, apartment_map: Path, out_s: float, grace: str | None) -> None:
    pytest.importorskip("can")
    can_devices = pytest.importorskip("drivers.sim.can_devices")

    links, channel = tmp_path / "dev", f"reconnect-{uuid.uuid4().hex[:8]}"
    route = tmp_path / "route.yaml"
    route.write_text(ROUTE)
    sets = ["base.backend=a300", "base.a300.interface=virtual", f"base.a300.channel={channel}",
            "beacon.backend=marvelmind", f"beacon.url={links / 'marvelmind'}", f"map.path={apartment_map}"]
    if grace is not None:
        sets.append(f"base.reconnect_grace_s={grace}")
    args = ["--waypoints", str(route), *[a for s in sets for a in ("--set", s)]]
    with _world([]) as world, can_devices.SimCanDevices(world, channel, link_dir=links) as devices:
        code, report, glitch = _run_nav(world, lambda: devices.lynx.set_silent(True),
                                        lambda: devices.lynx.set_silent(False), out_s, args, tmp_path / "report")
    _report_glitch(f"a300 silent {out_s} s, grace {grace or 'default'}", glitch, report)
    assert glitch.speeds_while_out and all(s == (0.0, 0.0) for s in glitch.speeds_while_out)
    if grace is None:
        assert code == 0, report["stopped"]
        assert [w["reached"] for w in report["waypoints"]] == [True, True]
        assert len(report["base_outages_s"]) == 1 and glitch.resumed_s is not None
    else:
        assert code == 3 and "base link lost for" in report["stopped"]
