"""Fixtures of the one Base contract suite (``test_base_contract.py``), parametrised over
backends: each real driver runs against its wire-level fake, and against real hardware when
asked for (``-m hardware`` plus ``--base-url`` / ``--can-channel``).

ADDING A BACKEND (e.g. ``a300``: the real A300 driver against fake Lynx nodes on python-can
``virtual``) takes a few lines:

1. subclass :class:`FakeHandle` around your fake (wire commands as per-side m/s, e-stop,
   silence, unplug/replug; ``child_prelude`` may return None if a subprocess cannot reach your
   fake, and the SIGTERM test then skips for you);
2. write a :class:`RigFactory` (``start_fake``, ``open_base`` and your pump's ``cycle_s``;
   open the driver with ``cmd_timeout_s=CMD_TIMEOUT_S``);
3. add it to ``RIGS`` (and, for hardware, a line in ``HARDWARE_RIGS`` naming the option).

Tests that drive a wheel or inject a fault call ``rig.require_fake()``, so the hardware
params only ever command zero.
"""

from __future__ import annotations

import contextlib
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Base
from helpers import WarpClock

REPO_ROOT = Path(__file__).resolve().parents[2]
CMD_TIMEOUT_S = 0.25


@dataclass(frozen=True)
class WireCommand:
    """A command as the device received it: side ground speeds in m/s, at ``t_s``
    (``time.monotonic()``)."""

    t_s: float
    left_mps: float
    right_mps: float

    @property
    def is_zero(self) -> bool:
        return self.left_mps == 0.0 and self.right_mps == 0.0


class FakeHandle(ABC):
    """What the suite may do to, and see of, the fake device behind a base."""

    #: the side speed limit the backend is configured with (m/s)
    max_wheel_mps: float = 1.0

    @abstractmethod
    def wire_commands(self, since_s: float = float("-inf")) -> list[WireCommand]: ...

    def wait_for_wire(self, predicate: Callable[[WireCommand], bool], timeout_s: float,
                      since_s: float | None = None) -> WireCommand | None:
        """The first command at or after ``since_s`` (default now) matching ``predicate``."""
        import time

        start_s = time.monotonic() if since_s is None else since_s
        deadline_s = time.monotonic() + timeout_s
        while True:
            for command in self.wire_commands(start_s):
                if predicate(command):
                    return command
            if time.monotonic() > deadline_s:
                return None
            time.sleep(0.01)

    @abstractmethod
    def set_estop(self, on: bool) -> None: ...

    @abstractmethod
    def set_silent(self, on: bool) -> None: ...

    @abstractmethod
    def unplug(self) -> None: ...

    @abstractmethod
    def replug(self) -> None: ...

    @abstractmethod
    def wheel_travel_m(self) -> tuple[float, float]: ...

    @abstractmethod
    def child_prelude(self) -> str | None:
        """Python source that, run in a fresh interpreter (cwd = repo root), binds ``base`` to
        a driver talking to this fake; None if a subprocess cannot reach the fake."""


class RigFactory(ABC):
    #: the backend's command period (its CommandPump rate), for "within the next cycle" checks
    cycle_s: float = 1.0 / 20.0

    @abstractmethod
    def start_fake(self, tmp_path: Path) -> contextlib.AbstractContextManager[FakeHandle]: ...

    @abstractmethod
    def open_base(self, fake: FakeHandle | None, *, clock: Clock = SYSTEM_CLOCK, **overrides: Any) -> Base:
        """The real driver on ``fake`` (None: on the hardware named by the options), on ``clock``."""


@dataclass
class BaseRig:
    name: str
    base: Base
    fake: FakeHandle | None
    cmd_timeout_s: float
    cycle_s: float
    #: the driver's clock: real time until a test slows it down or jumps it forward
    clock: WarpClock

    def require_fake(self) -> FakeHandle:
        if self.fake is None:
            pytest.skip("needs the fake (drives the wheels or injects a fault)")
        return self.fake


# -- A200: the real driver against the fake MCU on a pty -------------------------------------------
class A200FakeHandle(FakeHandle):
    def __init__(self, mcu: Any):
        self.mcu = mcu

    def wire_commands(self, since_s: float = float("-inf")) -> list[WireCommand]:
        return [WireCommand(t, c.left_mps, c.right_mps) for t, c in self.mcu.wheel_commands(since_s)]

    def set_estop(self, on: bool) -> None:
        self.mcu.estop = on

    def set_silent(self, on: bool) -> None:
        self.mcu.faults.silent = on

    def unplug(self) -> None:
        self.mcu.unplug()

    def replug(self) -> None:
        self.mcu.replug()

    def wheel_travel_m(self) -> tuple[float, float]:
        left, right = self.mcu.travel_m
        return float(left), float(right)

    def child_prelude(self) -> str | None:
        return ("from drivers.husky.a200 import A200Base, A200Settings\n"
                f"base = A200Base({self.mcu.path!r}, A200Settings(**{A200_TEST_SETTINGS!r}), cmd_timeout_s=0.25)\n")


A200_TEST_SETTINGS: dict[str, Any] = {"reconnect_backoff_s": 0.1, "reconnect_backoff_max_s": 0.3,
                                      "silence_timeout_s": 0.5, "connect_timeout_s": 3.0}


class A200Rig(RigFactory):
    def __init__(self, url: str | None = None):
        self.url = url

    @contextlib.contextmanager
    def start_fake(self, tmp_path: Path) -> Iterator[FakeHandle]:
        from drivers.fake.husky_a200 import FakeA200

        with FakeA200(link_path=tmp_path / "husky-a200") as mcu:
            yield A200FakeHandle(mcu)

    def open_base(self, fake: FakeHandle | None, *, clock: Clock = SYSTEM_CLOCK, **overrides: Any) -> Base:
        from drivers.husky.a200 import A200Base, A200Settings

        url = fake.mcu.path if isinstance(fake, A200FakeHandle) else self.url
        assert url is not None
        settings = A200Settings(**{**A200_TEST_SETTINGS, **overrides})
        return A200Base(url, settings, cmd_timeout_s=CMD_TIMEOUT_S, clock=clock)


# -- A300: the real driver against fake Lynx nodes on python-can virtual ---------------------------
class A300FakeHandle(FakeHandle):
    """Wire commands are rebuilt from the demands the fake nodes received: one per pump cycle,
    at node 104's frame (the last of a cycle), left = node 101, right = node 104 reversed."""

    R_M = 0.1625
    # float32 on the wire: a demand at the limit reads back a few 1e-8 m/s above it
    max_wheel_mps = 1.0 * (1 + 1e-6)

    def __init__(self, lynx: Any):
        self.lynx = lynx

    def wire_commands(self, since_s: float = float("-inf")) -> list[WireCommand]:
        latest: dict[int, float] = {}
        commands = []
        for t_s, node_id, radps in list(self.lynx.demand_log):
            latest[node_id] = radps
            if node_id == 104 and 101 in latest and t_s >= since_s:
                commands.append(WireCommand(t_s, latest[101] * self.R_M, -latest[104] * self.R_M))
        return commands

    def set_estop(self, on: bool) -> None:
        self.lynx.set_estop(on)

    def set_silent(self, on: bool) -> None:
        self.lynx.set_silent(on)

    # the A300's vcan0 is the host's own interface: when the MCU bridge goes away it stays up
    # and simply carries nothing either way, which is what a silent set of nodes looks like
    def unplug(self) -> None:
        self.lynx.set_silent(True)

    def replug(self) -> None:
        self.lynx.set_silent(False)

    def wheel_travel_m(self) -> tuple[float, float]:
        left = (self.lynx.travel_rad(101) + self.lynx.travel_rad(102)) / 2 * self.R_M
        right = -(self.lynx.travel_rad(103) + self.lynx.travel_rad(104)) / 2 * self.R_M
        return left, right

    def child_prelude(self) -> str | None:
        return None  # python-can virtual is in-process; test_a300.py has its own SIGTERM test


class A300Rig(RigFactory):
    def __init__(self, channel: str | None = None):
        self.channel = channel

    @contextlib.contextmanager
    def start_fake(self, tmp_path: Path) -> Iterator[FakeHandle]:
        from drivers.fake.lynx import FakeLynx

        with FakeLynx(f"contract-{tmp_path.name}", watchdog_s=0.5) as lynx:
            yield A300FakeHandle(lynx)

    def open_base(self, fake: FakeHandle | None, *, clock: Clock = SYSTEM_CLOCK, **overrides: Any) -> Base:
        from drivers.husky.a300 import A300Base, A300Params

        # no host-side acceleration ramp here: the suite checks the first frame's value
        params = A300Params(**{"max_linear_mps": 1.0, "max_accel_mps2": 1e6, "feedback_timeout_s": 0.3,
                               "reconnect_backoff_s": 0.1, **overrides})
        if isinstance(fake, A300FakeHandle):
            return A300Base("virtual", fake.lynx.channel, params=params, cmd_timeout_s=CMD_TIMEOUT_S, clock=clock)
        assert self.channel is not None
        return A300Base("socketcan", self.channel, params=params, cmd_timeout_s=CMD_TIMEOUT_S, clock=clock)


#: backend name -> factory for the fake-backed params (always run)
RIGS: dict[str, Callable[[], RigFactory]] = {
    "a200": A200Rig,
    "a300": A300Rig,
}
#: hardware param name -> (command-line option, factory taking the option's value)
HARDWARE_RIGS: dict[str, tuple[str, Callable[[str], RigFactory]]] = {
    "a200-hardware": ("--base-url", lambda url: A200Rig(url)),
    "a300-hardware": ("--can-channel", lambda channel: A300Rig(channel)),
}


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    for fixture in ("base_rig", "base_fake"):
        if fixture not in metafunc.fixturenames:
            continue
        params: list[Any] = [pytest.param(name, id=name) for name in RIGS]
        for name, (option, _) in HARDWARE_RIGS.items():
            if metafunc.config.getoption(option) is not None:
                params.append(pytest.param(name, id=name, marks=pytest.mark.hardware))
        metafunc.parametrize(fixture, params, indirect=True)


def _factory(request: pytest.FixtureRequest) -> tuple[RigFactory, bool]:
    name = request.param
    if name in RIGS:
        return RIGS[name](), False
    option, make = HARDWARE_RIGS[name]
    if "hardware" not in (request.config.option.markexpr or ""):
        pytest.skip("real hardware runs only with -m hardware")
    return make(request.config.getoption(option)), True


@pytest.fixture
def base_fake(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[FakeHandle]:
    """Only the fake (for tests that run the driver in a subprocess)."""
    factory, hardware = _factory(request)
    if hardware:
        pytest.skip("needs the fake")
    with factory.start_fake(tmp_path) as fake:
        yield fake


@pytest.fixture
def base_rig(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[BaseRig]:
    factory, hardware = _factory(request)
    with contextlib.ExitStack() as stack:
        fake = None if hardware else stack.enter_context(factory.start_fake(tmp_path))
        clock = WarpClock()
        base = factory.open_base(fake, clock=clock)
        stack.callback(base.close)
        yield BaseRig(request.param, base, fake, cmd_timeout_s=CMD_TIMEOUT_S, cycle_s=factory.cycle_s, clock=clock)


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), env.get("PYTHONPATH", "")])
    return env

