"""Contact with what the map missed, through the real drivers (issue 10 §1, DESIGN.md §8.6).

The simulated cabin runs in real time behind the wire-level fakes: the fake A200 MCU on a pty
(:class:`drivers.sim.ptys.SimSerialDevices`, what ``huskyloc sim devices`` runs) or fake Lynx
nodes on python-can ``virtual`` (:class:`drivers.sim.can_devices.SimCanDevices`), and the fake
Marvelmind on a pty, with the real ``A200Base``/``A300Base`` and ``MarvelmindBeacon``. The map
the daemons get has every piece of furniture painted free, and the robot starts 0.5 m in front
of the kitchen stools, facing them. The simulator's own record of each push
(``world.robot.contact_episodes``: first blocked step until the command into the obstacle
stops) is the ground truth: every episode ≤ 1.0 s, ≤ 1.5 s with wheel slip, and no sample
taken while pinned. The camera stand-in makes black 64 × 48 frames (no camera crosses a wire).
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from drivers.contracts import Camera
from drivers.sim.geometry import build_solids
from drivers.sim.mapgen import rasterise, write_map
from drivers.sim.robot import ContactEpisode
from drivers.sim.world import SimWorld
from drivers.types import Frame
from huskyloc.capture.daemon import CaptureLimits, CaptureSafetyStopError
from huskyloc.capture.session import capture_session
from huskyloc.cli import main
from huskyloc.config import Config, load_config
from huskyloc.dataset import read_dataset
from huskyloc.devices import Devices, open_devices
from huskyloc.simworld import open_sim_world
from huskyloc.teleop.codec import JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, JsEvent
from huskyloc.teleop.inputs import GamepadInput

#: facing south, 0.5 m in front of the stools at y 2.95 (the island behind them)
FACING_STOOLS = "sim.start=[3.0, 4.2, -90]"
BACKENDS = [("a200", False), ("a200", True), ("a300", False), ("a300", True)]


def episode_limit_s(slip: bool) -> float:
    return 1.5 if slip else 1.0


class BlackCamera(Camera):
    """A 30 fps camera stand-in on the wall clock (the drivers' clock)."""

    def __init__(self, fps: float = 30.0):
        super().__init__()
        self.period_s = 1.0 / fps
        self._next_s = time.monotonic()
        self._seq = 0

    def _grab(self, timeout_s: float) -> Frame | None:
        wait_s = self._next_s - time.monotonic()
        if wait_s > timeout_s:
            time.sleep(timeout_s)
            return None
        time.sleep(max(0.0, wait_s))
        self._next_s = max(self._next_s + self.period_s, time.monotonic())
        self._seq += 1
        return Frame(np.zeros((48, 64, 3), np.uint8), time.monotonic(), self._seq)

    def _close(self) -> None:
        pass


def unmapped_map(world: SimWorld, out_dir: Path) -> Path:
    """The world's map with every object painted free: walls only."""
    bare = dataclasses.replace(world.spec, objects=())
    return write_map(rasterise(bare, build_solids(bare)), out_dir, f"{world.spec.name}-unmapped")


@dataclasses.dataclass
class Rig:
    config: Config
    devices: Devices
    world: SimWorld
    #: world (sim) time + offset = the drivers' monotonic time
    offset_s: float

    def episodes(self) -> list[ContactEpisode]:
        episodes = list(self.world.robot.contact_episodes)
        still = self.world.robot.open_episode_s
        if still is not None:  # still pushing at the end: as long as it has lasted so far
            episodes.append(ContactEpisode(still, self.world.clock.monotonic() - still, 0.0, 0.0, (), False))
        return episodes

    def pinned(self, t_mono_s: float) -> bool:
        return any(e.t_start_s <= t_mono_s - self.offset_s <= e.t_start_s + e.duration_s for e in self.episodes())


@contextmanager
def wire_rig(tmp_path: Path, backend: str, *, slip: bool, extra: tuple[str, ...] = ()) -> Iterator[Rig]:
    from drivers.sim.can_devices import SimCanDevices
    from drivers.sim.ptys import SimSerialDevices

    common = [FACING_STOOLS, f"sim.wheel_slip={str(slip).lower()}", "camera.width=64", "camera.height=48",
              *extra]
    sim_config = load_config(None, common)
    world = open_sim_world(sim_config, realtime_factor=1.0)
    fakes: SimSerialDevices | SimCanDevices
    try:
        sim = sim_config.sim
        beacon = {"beacon_noise_m": sim.beacon_noise_m, "beacon_rate_hz": sim.beacon_rate_hz,
                  "heading_noise_deg": sim.heading_noise_deg, "link_dir": tmp_path / "dev"}
        if backend == "a200":
            fakes = SimSerialDevices(world, **beacon)  # type: ignore[arg-type]
            base = ["base.backend=a200", f"base.a200.url={fakes.husky_path}"]
        else:
            channel = f"contact-{os.getpid()}-{tmp_path.name}"
            fakes = SimCanDevices(world, channel, **beacon)  # type: ignore[arg-type]
            base = ["base.backend=a300", "base.a300.interface=virtual", f"base.a300.channel={channel}"]
        map_path = unmapped_map(world, tmp_path / "map")
        config = load_config(None, [*common, *base, "beacon.backend=marvelmind", f"beacon.url={fakes.marvelmind_path}",
                                    f"map.path={map_path}", "camera.backend=replay"])
        try:
            with open_devices(config, camera=False) as devices:
                devices.camera = BlackCamera()
                yield Rig(config, devices, world, time.monotonic() - world.clock.monotonic())
        finally:
            fakes.close()
    finally:
        world.close()


def check_episodes(rig: Rig, slip: bool) -> list[ContactEpisode]:
    episodes = rig.episodes()
    assert episodes, "it never touched the unmapped furniture"
    longest = max(e.duration_s for e in episodes)
    assert longest <= episode_limit_s(slip), [dataclasses.asdict(e) for e in episodes]
    return episodes


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("backend", "slip"), BACKENDS)
def test_random_walk_into_unmapped_furniture(tmp_path: Path, backend: str, slip: bool) -> None:
    out = tmp_path / "ds"
    # turns of at most 5 degrees and long legs: the first leg goes straight into the stools
    walk = ("capture.turn_min_deg=0", "capture.turn_max_deg=5", "capture.leg_min_m=2", "capture.leg_max_m=2",
            "capture.seed=4")
    with wire_rig(tmp_path, backend, slip=slip, extra=walk) as rig:
        with capture_session(rig.config, rig.devices, mode="random-walk", out_dir=out,
                             limits=CaptureLimits(duration_s=7.0)) as daemon:
            try:
                daemon.run()
            except CaptureSafetyStopError:  # three contacts close together: latched, also fine
                assert rig.devices.base is not None and rig.devices.base.estop_latched
        episodes = check_episodes(rig, slip)
        assert daemon.stats.contacts >= 1 and daemon.stats.contacts + daemon.stats.collisions >= len(episodes)
        rows = read_dataset(out).rows
        assert not [r.t_mono_s for r in rows if rig.pinned(r.t_mono_s)]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("backend", "slip"), [("a200", False), ("a300", True)])
def test_teleop_stick_held_into_unmapped_furniture(tmp_path: Path, backend: str, slip: bool) -> None:
    fifo = tmp_path / "js0"
    os.mkfifo(fifo)
    teleop = (f"capture.teleop.device={fifo}", "capture.teleop.reopen_interval_s=0.05")
    with wire_rig(tmp_path, backend, slip=slip, extra=teleop) as rig:
        pad = GamepadInput(rig.config.capture.teleop, rig.devices.clock)
        stop = threading.Event()

        def operator() -> None:  # stick full forward with the dead-man held, until the end
            fd = -1
            while fd < 0 and not stop.is_set():
                try:
                    fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
                except OSError:  # ENXIO until the reader has the FIFO open
                    time.sleep(0.01)
            if fd >= 0:
                os.write(fd, b"".join(e.pack() for e in (
                    JsEvent(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, 4), JsEvent(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 1),
                    JsEvent(1, -32767, JS_EVENT_AXIS, 1), JsEvent(2, 1, JS_EVENT_BUTTON, 4))))
                stop.wait(30)
                os.close(fd)

        thread = threading.Thread(target=operator, daemon=True)
        thread.start()
        try:
            with capture_session(rig.config, rig.devices, mode="teleop", out_dir=tmp_path / "ds",
                                 limits=CaptureLimits(duration_s=5.0), teleop_input=pad) as daemon:
                daemon.run()
        finally:
            stop.set()
            thread.join(5)
        episodes = check_episodes(rig, slip)
        assert len(episodes) == 1  # latched: the held stick does not push again
        base = rig.devices.base
        assert base is not None and base.estop_latched and base.estop_reason == "collision"
        assert daemon.stats.contacts == 1
        assert not [r for r in read_dataset(tmp_path / "ds").rows if rig.pinned(r.t_mono_s)]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("backend", "slip"), [("a200", True), ("a300", False)])
def test_nav_step_into_an_unmapped_box_is_a_safety_stop(tmp_path: Path, backend: str, slip: bool,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    route = tmp_path / "route.yaml"
    route.write_text("waypoints:\n  - {x_m: 3.0, y_m: 1.2}\n")  # beyond the stools and the island
    with wire_rig(tmp_path, backend, slip=slip) as rig:
        rig.devices.base.close()  # type: ignore[union-attr]  # nav opens its own, from the same config
        rig.devices.beacon.close()  # type: ignore[union-attr]
        sets = [item for key, value in _overrides(rig.config) for item in ("--set", f"{key}={value}")]
        code = main(["nav", *sets, "--set", "nav.pose_source=beacon", "--waypoints", str(route),
                     "--report", str(tmp_path / "report"), "--log-level", "warning"])
        assert code == 3
        assert '"event": "nav.contact"' in capsys.readouterr().err
        check_episodes(rig, slip)


def _overrides(config: Config) -> list[tuple[str, str]]:
    base = config.base
    items = [("base.backend", base.backend), ("beacon.backend", "marvelmind"), ("beacon.url", config.beacon.url),
             ("map.path", str(config.map.path)), ("sim.start", "[3.0, 4.2, -90]")]
    if base.backend == "a200":
        items.append(("base.a200.url", base.a200.url))
    else:
        items += [("base.a300.interface", base.a300.interface), ("base.a300.channel", base.a300.channel)]
    return items
