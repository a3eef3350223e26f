"""The Beacon contract (``drivers/contracts.py``, DESIGN.md §3), one suite for every backend:

- ``marvelmind``: the real reader against the wire-level fake hedgehog on a pty;
- ``sim``: the simulated hedgehog on a stepped world (time passes only when the test steps it);
- ``replay-dataset`` / ``replay-capture``: :class:`ReplayBeacon` playing a recorded dataset's
  poses and a raw byte capture, on its own thread and the real clock;
- ``marvelmind-hardware``: a real hedgehog or modem, with ``-m hardware --beacon-url=PORT``
  (tests that inject something skip there).

What the contract promises: fixes reach every listener (one failing listener does not stop
the others, a removed one hears nothing more); ``latest(max_age_s)`` is a *valid* fix of the
selected address no older than ``max_age_s``, else ``None`` — never an invalid or old value;
timestamps are on the beacon's clock, never ahead of it, and never go back for an address;
``close()`` is idempotent, and a closed beacon publishes nothing more.

No assertion rests on a real-time margin: what must happen is waited for with generous
deadlines (real time for threaded backends, stepped time for the sim), and "nothing more
arrives" is only ever checked after the fact.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.clock import Clock
from drivers.contracts import Beacon
from drivers.types import BeaconFix, ImuSample
from helpers import wait_until

pytestmark = pytest.mark.timeout(60)

#: generous age for "a fresh fix is there" on a loaded machine (threaded backends stamp a fix
#: when it was due or received, and the test may run a while later)
FRESH_S = 5.0
FIX_ADDRESS = 7


@dataclass
class Heard:
    """A thread-safe listener: every item with the beacon clock's time when it arrived."""

    clock: Clock
    lock: threading.Lock = field(default_factory=threading.Lock)
    items: list[tuple[float, BeaconFix | ImuSample]] = field(default_factory=list)

    def __call__(self, item: BeaconFix | ImuSample) -> None:
        arrived_s = self.clock.monotonic()
        with self.lock:
            self.items.append((arrived_s, item))

    def fixes(self) -> list[BeaconFix]:
        with self.lock:
            return [i for _, i in self.items if isinstance(i, BeaconFix)]

    def timed_fixes(self) -> list[tuple[float, BeaconFix]]:
        with self.lock:
            return [(t, i) for t, i in self.items if isinstance(i, BeaconFix)]


@dataclass
class BeaconRig:
    name: str
    beacon: Beacon
    #: lets time pass until ``predicate()`` holds; False after ``timeout_s`` of the rig's time
    wait: Callable[[Callable[[], object], float], bool]
    #: make the source fall silent (None: the backend cannot be silenced from outside)
    silence: Callable[[], None] | None = None
    hardware: bool = False

    def require_fake(self) -> None:
        if self.hardware:
            pytest.skip("needs the fake (injects something)")


def _real_wait(predicate: Callable[[], object], timeout_s: float) -> bool:
    return bool(wait_until(predicate, timeout_s))


# -- backends ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def marvelmind_rig(tmp_path: Path, *, invalid: bool = False, url: str | None = None) -> Iterator[BeaconRig]:
    from drivers.fake.marvelmind import FakeMarvelmind
    from drivers.marvelmind.reader import MarvelmindBeacon

    fast = {"reconnect_backoff_s": 0.05, "reconnect_backoff_max_s": 0.2, "stall_limit_s": 0.1}
    with contextlib.ExitStack() as stack:
        fake = None
        if url is None:
            pose = (lambda: None) if invalid else (lambda: (1.0, 2.0, 0.3, 90.0))
            fake = stack.enter_context(FakeMarvelmind(pose, address=FIX_ADDRESS, rate_hz=40.0,
                                                      link_path=tmp_path / "marvelmind"))
            url = fake.path
        beacon = MarvelmindBeacon(url, **fast)  # type: ignore[arg-type]
        stack.callback(beacon.close)
        silence = (lambda: fake.stall(3600.0)) if fake is not None else None
        yield BeaconRig("marvelmind" if fake is not None else "marvelmind-hardware", beacon, _real_wait, silence,
                        hardware=fake is None)


ROOM = {
    "name": "room",
    "outline": [[0, 0], [10, 0], [10, 6], [0, 6]],
    "materials": {"red": {"rgb": [0.9, 0.05, 0.05]}},
    "objects": [],
    "robot": {"start": [2.0, 3.0, 0.5]},
}


@contextlib.contextmanager
def sim_rig(tmp_path: Path, *, invalid: bool = False) -> Iterator[BeaconRig]:
    if invalid:
        pytest.skip("the sim beacon always measures")
    from drivers.sim.devices import SimBeacon
    from drivers.sim.spec import parse_world
    from drivers.sim.world import WorldOptions, open_world

    world = open_world(parse_world(ROOM, "<room>"), WorldOptions(realtime_factor=0, seed=1))
    beacon = SimBeacon(world, address=FIX_ADDRESS)

    def wait(predicate: Callable[[], object], timeout_s: float) -> bool:
        deadline_s = world.clock.monotonic() + timeout_s
        while not predicate():
            if world.clock.monotonic() >= deadline_s:
                return False
            world.clock.sleep(0.01)  # stepped time: the physics and the beacon keep pace
        return True

    try:
        yield BeaconRig("sim", beacon, wait)
    finally:
        beacon.close()
        world.close()


def _recorded_track(count: int) -> list[tuple[float, float, float, float]]:
    """(t_s, x_m, y_m, yaw_rad) at 20 Hz round a circle."""
    return [(50.0 + 0.05 * k, 2.0 + math.cos(0.1 * k), 3.0 + math.sin(0.1 * k),
             math.remainder(0.1 * k + math.pi / 2, math.tau)) for k in range(count)]


@contextlib.contextmanager
def replay_dataset_rig(tmp_path: Path, *, invalid: bool = False) -> Iterator[BeaconRig]:
    if invalid:
        pytest.skip("a dataset records only valid poses")
    from drivers.marvelmind.replay import DatasetReplayBeacon
    from huskyloc.dataset import DatasetWriter, Sample

    root = tmp_path / "run"
    with DatasetWriter(root, mode="teleop", fsync=False) as writer:
        for t_s, x_m, y_m, yaw_rad in _recorded_track(40):
            writer.append(Sample(np.zeros((8, 8, 3), np.uint8), x_m=x_m, y_m=y_m, yaw_rad=yaw_rad, t_mono_s=t_s))
    with DatasetReplayBeacon(root, address=FIX_ADDRESS, loop=True) as beacon:
        yield BeaconRig("replay-dataset", beacon, _real_wait)


@contextlib.contextmanager
def replay_capture_rig(tmp_path: Path, *, invalid: bool = False) -> Iterator[BeaconRig]:
    from drivers.marvelmind.codec import encode
    from drivers.marvelmind.packets import Code, Position
    from drivers.marvelmind.replay import ReplayBeacon

    capture = tmp_path / "marvelmind.bin"
    frames = []
    for t_s, x_m, y_m, yaw_rad in _recorded_track(40):
        heading_decideg = round(math.degrees(yaw_rad) % 360.0 * 10)
        frames.append(encode(Position(Code.POSITION_RT, FIX_ADDRESS, round(x_m, 3), round(y_m, 3), 0.3,
                                      flags=0x01 if invalid else 0x00, orientation=0x1000 | heading_decideg,
                                      timestamp=round(1.7e12 + 1000 * t_s), latency_ms=0)))
    capture.write_bytes(b"".join(frames))
    with ReplayBeacon.from_capture(capture, loop=True) as beacon:
        yield BeaconRig("replay-capture", beacon, _real_wait)


RIGS: dict[str, Callable[..., contextlib.AbstractContextManager[BeaconRig]]] = {
    "marvelmind": marvelmind_rig,
    "sim": sim_rig,
    "replay-dataset": replay_dataset_rig,
    "replay-capture": replay_capture_rig,
}


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "beacon_backend" not in metafunc.fixturenames:
        return
    params: list[Any] = [pytest.param(name, id=name) for name in RIGS]
    if metafunc.config.getoption("--beacon-url") is not None:
        params.append(pytest.param("marvelmind-hardware", id="marvelmind-hardware", marks=pytest.mark.hardware))
    metafunc.parametrize("beacon_backend", params)


@pytest.fixture
def open_rig(beacon_backend: str, tmp_path: Path,
             request: pytest.FixtureRequest) -> Iterator[Callable[..., BeaconRig]]:
    """``open_rig(invalid=False)``: the backend's beacon (``invalid``: its source reports only
    fixes flagged unavailable; skips where that cannot be arranged)."""
    with contextlib.ExitStack() as stack:
        def open_(*, invalid: bool = False) -> BeaconRig:
            if beacon_backend == "marvelmind-hardware":
                if "hardware" not in (request.config.option.markexpr or ""):
                    pytest.skip("real hardware runs only with -m hardware")
                if invalid:
                    pytest.skip("needs the fake (injects invalid fixes)")
                url = str(request.config.getoption("--beacon-url"))
                return stack.enter_context(marvelmind_rig(tmp_path, url=url))
            return stack.enter_context(RIGS[beacon_backend](tmp_path, invalid=invalid))

        yield open_


@pytest.fixture
def rig(open_rig: Callable[..., BeaconRig]) -> BeaconRig:
    return open_rig()


def heard_fixes(rig: BeaconRig, count: int) -> Heard:
    heard = Heard(rig.beacon.clock)
    rig.beacon.add_listener(heard)
    assert rig.wait(lambda: len(heard.fixes()) >= count, 20.0), f"{len(heard.fixes())} fixes heard"
    return heard


# -- the suite -------------------------------------------------------------------------------------
def test_fixes_reach_listeners_and_latest(rig: BeaconRig) -> None:
    heard = heard_fixes(rig, 5)
    assert all(isinstance(item, BeaconFix | ImuSample) for _, item in heard.items)
    fix = rig.beacon.latest(FRESH_S)
    assert fix is not None and fix.valid
    assert all(math.isfinite(v) for v in (fix.x_m, fix.y_m, fix.z_m))
    assert fix.heading_rad is None or -math.pi < fix.heading_rad <= math.pi
    assert fix.address in rig.beacon.addresses()
    if not rig.hardware:
        assert fix.address == FIX_ADDRESS
        assert rig.beacon.latest(FRESH_S, address=FIX_ADDRESS) is not None


def test_timestamps_are_on_the_beacon_clock_and_never_go_back(rig: BeaconRig) -> None:
    heard = heard_fixes(rig, 12)
    by_address: dict[int, list[float]] = {}
    for arrived_s, fix in heard.timed_fixes():
        assert fix.t_mono_s <= arrived_s + 1e-9  # never stamped ahead of the clock that delivered it
        by_address.setdefault(fix.address, []).append(fix.t_mono_s)
    for times in by_address.values():
        assert all(b >= a for a, b in itertools.pairwise(times))
    newest = max(f.t_mono_s for f in heard.fixes())
    assert rig.beacon.clock.monotonic() - newest < 60.0  # this process's clock, not the device's


def test_latest_is_never_older_than_asked(rig: BeaconRig) -> None:
    heard_fixes(rig, 3)
    for max_age_s in (FRESH_S, 0.5, 0.05, 1e-6, 0.0, -1.0):
        asked_s = rig.beacon.clock.monotonic()
        fix = rig.beacon.latest(max_age_s)
        assert fix is None or (fix.valid and asked_s - fix.t_mono_s <= max_age_s), (max_age_s, fix)
    assert rig.beacon.latest(-1.0) is None


def test_an_address_never_heard_has_no_fix(rig: BeaconRig) -> None:
    heard_fixes(rig, 3)
    unheard = next(a for a in range(254, 0, -1) if a not in rig.beacon.addresses())
    assert rig.beacon.latest(FRESH_S, address=unheard) is None


def test_invalid_fixes_are_published_but_never_latest(open_rig: Callable[..., BeaconRig]) -> None:
    rig = open_rig(invalid=True)
    heard = heard_fixes(rig, 5)
    assert not any(f.valid for f in heard.fixes())
    assert rig.beacon.latest(FRESH_S) is None
    assert rig.beacon.latest(FRESH_S, address=FIX_ADDRESS) is None


def test_a_failing_listener_does_not_stop_the_others(rig: BeaconRig) -> None:
    def explode(item: BeaconFix | ImuSample) -> None:
        raise RuntimeError("listener bug")

    rig.beacon.add_listener(explode)
    heard = heard_fixes(rig, 5)
    assert rig.beacon.latest(FRESH_S) is not None
    assert len(heard.fixes()) >= 5


def test_a_removed_listener_hears_nothing_more(rig: BeaconRig) -> None:
    removed = heard_fixes(rig, 3)
    rig.beacon.remove_listener(removed)
    count = len(removed.items)
    heard_fixes(rig, 5)  # fixes kept flowing to the others meanwhile
    assert len(removed.items) == count


def test_silent_source_reads_stale(rig: BeaconRig) -> None:
    if rig.silence is None:
        pytest.skip(f"{rig.name} cannot be silenced from outside")
    heard_fixes(rig, 3)
    rig.silence()
    assert rig.wait(lambda: rig.beacon.latest(0.3) is None, 20.0)
    stale_s = rig.beacon.clock.monotonic()
    fix = rig.beacon.latest(0.3)
    assert fix is None or stale_s - fix.t_mono_s <= 0.3  # and it stays that way: never an old value


def test_close_is_idempotent_and_a_closed_beacon_publishes_nothing(rig: BeaconRig) -> None:
    heard = heard_fixes(rig, 3)
    rig.beacon.close()
    closed_s = rig.beacon.clock.monotonic()
    assert rig.beacon.closed
    count = len(heard.items)
    rig.wait(lambda: False, 0.5)  # let time pass (stepped, or real): a live beacon would publish
    assert len(heard.items) == count
    fix = rig.beacon.latest(FRESH_S)
    assert fix is None or fix.t_mono_s <= closed_s
    rig.beacon.close()
    assert rig.beacon.closed


def test_the_context_manager_closes(rig: BeaconRig) -> None:
    with rig.beacon as beacon:
        assert beacon is rig.beacon
    assert rig.beacon.closed

