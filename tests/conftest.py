"""Test-wide fixtures: environment scrub, hardware opt-in options."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, settings

# no per-example deadline and no "too slow" health check: on a loaded 2-core machine a cheap
# example can take longer than hypothesis' 200 ms, which is a timing flake, not a finding
settings.register_profile("huskyloc", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("huskyloc")

# MuJoCo reads MUJOCO_GL once, at import; a test module may import it during collection, before
# any fixture runs, so the choice is made here, at conftest import
os.environ.setdefault("MUJOCO_GL", "egl")

SCRUBBED_ENV = ("HUSKYLOC_CONFIG", "NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hardware", "real devices (tests marked -m hardware)")
    group.addoption("--beacon-url", default=None, help="Marvelmind port, e.g. /dev/ttyACM0")
    group.addoption("--base-url", default=None, help="Husky A200 serial port, e.g. /dev/ttyUSB0")
    group.addoption("--can-channel", default=None, help="A300 CAN channel, e.g. vcan0")
    group.addoption("--camera", default=None, help="V4L2 device, e.g. /dev/video0")


@pytest.fixture(autouse=True)
def _scrub_env(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    for name in SCRUBBED_ENV:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    yield


@pytest.fixture(autouse=True)
def _reset_structlog() -> Iterator[None]:
    # huskyloc.cli.main() points structlog at the sys.stderr of the moment, which under pytest
    # is a capture stream closed after the test: later tests' log calls would then raise
    yield
    import structlog

    structlog.reset_defaults()
