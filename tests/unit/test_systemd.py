"""sd_notify against real datagram sockets, the loop watchdog, and the unit files' lint."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from helpers.clocks import ScriptedClock
from helpers.units import verify_unit
from helpers.waiting import wait_until
from huskyloc.cli import main
from huskyloc.cli.install_service import render_unit
from huskyloc.errors import InputError
from huskyloc.nav.watchdog import LoopWatchdog, SystemdListener
from huskyloc.systemd import Notifier

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def fs_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    yield path, sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"huskyloc-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    yield "@" + name, sock
    sock.close()


def _recv(sock: socket.socket) -> str:
    return sock.recv(4096).decode()


def test_ready_status_stopping_over_a_path_socket(fs_socket: tuple[str, socket.socket]) -> None:
    path, sock = fs_socket
    with Notifier.from_environment({"NOTIFY_SOCKET": path}) as notifier:
        assert notifier.ready("loaded")
        assert _recv(sock) == "READY=1\nSTATUS=loaded"
        notifier.status("waypoint 2/8\nsecond line")
        assert _recv(sock) == "STATUS=waypoint 2/8 second line"
        notifier.stopping()
        assert _recv(sock) == "STOPPING=1"


def test_abstract_namespace_socket(abstract_socket: tuple[str, socket.socket]) -> None:
    name, sock = abstract_socket
    with Notifier.from_environment({"NOTIFY_SOCKET": name}) as notifier:
        notifier.notify(READY=1)
        assert _recv(sock) == "READY=1"


def test_watchdog_pings_rate_limited_and_only_for_this_pid(fs_socket: tuple[str, socket.socket]) -> None:
    path, sock = fs_socket
    clock = ScriptedClock(0.0, step_s=None)
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}
    with Notifier.from_environment(env, clock=clock) as notifier:
        assert notifier.watchdog_interval_s == 2.0
        assert notifier.watchdog()
        assert _recv(sock) == "WATCHDOG=1"
        clock.now_s += 0.2
        assert not notifier.watchdog()  # within a quarter interval
        clock.now_s += 0.4
        assert notifier.watchdog()
    other = Notifier.from_environment({**env, "WATCHDOG_PID": str(os.getpid() + 1)})
    assert other.watchdog_interval_s is None and not other.watchdog()
    other.close()


def test_without_notify_socket_everything_is_a_noop() -> None:
    notifier = Notifier.from_environment({})
    assert not notifier.enabled and not notifier.ready() and not notifier.watchdog()


def test_a_vanished_socket_does_not_raise(tmp_path: Path) -> None:
    with Notifier(str(tmp_path / "gone.sock")) as notifier:
        assert not notifier.ready()
        assert notifier.failures == 1


def test_systemd_listener_writes_status_lines(fs_socket: tuple[str, socket.socket]) -> None:
    from drivers.geometry import Pose2D
    from huskyloc.nav.types import PoseEstimate, Waypoint

    path, sock = fs_socket
    with Notifier(path) as notifier:
        listener = SystemdListener(notifier, visits=8)
        listener.on_waypoint(2, Waypoint(1.0, 2.0, "sofa"), "start", 0.0)
        assert _recv(sock) == "STATUS=waypoint 3/8 (sofa) start"
        listener.on_estimate(2, PoseEstimate(Pose2D(), "localiser"), 1.234)
        assert _recv(sock) == "STATUS=waypoint 3/8, distance 1.23 m (localiser)"


@pytest.mark.timeout(60)
def test_loop_watchdog_latches_an_estop_when_the_loop_stalls() -> None:
    """On a scripted clock: the watchdog thread polls in real time, but silence is measured on
    the clock the test moves, so a loaded machine cannot make a live loop look stalled."""
    from drivers.contracts import Base
    from drivers.types import BaseStatus, Odometry

    class IdleBase(Base):
        def odometry(self) -> Odometry:
            return Odometry(0.0, 0.0, 0.0, self.clock.monotonic())

        def status(self) -> BaseStatus:
            return BaseStatus(connected=True)

        def _close(self) -> None:
            pass

    clock = ScriptedClock(0.0, step_s=None)
    base = IdleBase()
    watchdog = LoopWatchdog(base, timeout_s=0.3, clock=clock).start()
    try:
        for _ in range(30):  # a live loop keeps it quiet: never more than 0.1 s of silence
            watchdog.heartbeat()
            clock.now_s += 0.1
            time.sleep(0.005)  # let the watchdog thread look at it now and then
        assert not watchdog.tripped and not base.estop_latched
        base.set_velocity(0.5, 0.0)
        clock.now_s += 0.8  # the loop hangs
        assert wait_until(lambda: watchdog.tripped, timeout_s=30.0)
        assert base.estop_latched and base.estop_reason == "navigation loop stalled"
        assert base.current_command().is_zero
    finally:
        watchdog.stop()
        base.close()


# -- unit files -----------------------------------------------------------------------------------
def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    template = (REPO / "systemd" / "huskyloc-nav.service").read_text(encoding="utf-8")
    unit = tmp_path / "huskyloc-nav.service"
    unit.write_text(render_unit(template, sys.executable), encoding="utf-8")
    verify_unit(unit)


def test_lint_catches_a_broken_unit(tmp_path: Path) -> None:
    template = (REPO / "systemd" / "huskyloc-nav.service").read_text(encoding="utf-8")
    broken = render_unit(template, sys.executable).replace("WatchdogSec=", "WatchdgSec=")
    unit = tmp_path / "huskyloc-nav.service"
    unit.write_text(broken, encoding="utf-8")
    with pytest.raises(AssertionError, match="WatchdgSec"):
        verify_unit(unit)


def test_unit_has_the_required_settings() -> None:
    text = (REPO / "systemd" / "huskyloc-nav.service").read_text(encoding="utf-8")
    for setting in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "User=huskyloc",
                    "SupplementaryGroups=dialout video", "ProtectSystem=strict", "NoNewPrivileges=yes",
                    "PrivateTmp=yes", "ReadWritePaths=", "/etc/huskyloc/huskyloc.yaml",
                    "RestartPreventExitStatus=2 3 5"):
        assert setting in text, setting


def test_udev_rules_name_the_three_devices() -> None:
    import re

    text = (REPO / "systemd" / "99-huskyloc.rules").read_text(encoding="utf-8")
    for name in ('SYMLINK+="husky"', 'SYMLINK+="marvelmind"', 'SYMLINK+="huskyloc-camera"'):
        assert name in text
    # udev syntax (udevadm verify needs systemd >= 254): KEY[{attr}] op "value", comma separated
    pair = re.compile(r'^[A-Z_]+(\{[A-Za-z0-9_]+\})?(==|!=|\+=|=|:=)"[^"]*"$')
    for line in text.splitlines():
        if line.strip() and not line.startswith("#"):
            assert all(pair.match(p.strip()) for p in line.split(", ")), line


# an executable no sandbox hides, on every machine (a checkout may sit under /home or /tmp)
EXECUTABLE = shutil.which("true") or "/bin/true"
UNITS = ("huskyloc-nav.service", "huskyloc-capture.service")
MAX_EXPOSURE = 2.5


def _exposure(unit: Path) -> float:
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze not installed")
    out = subprocess.run([tool, "security", "--offline=true", "--no-pager", str(unit)],
                         capture_output=True, text=True, timeout=120)
    found = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", out.stdout + out.stderr)
    assert found, out.stdout[-2000:] + out.stderr[-2000:]
    return float(found.group(1))


@pytest.mark.timeout(240)
@pytest.mark.parametrize("name", UNITS)
def test_unit_exposure_is_at_most_2_5(tmp_path: Path, name: str) -> None:
    unit = tmp_path / name
    unit.write_text(render_unit((REPO / "systemd" / name).read_text(encoding="utf-8"), EXECUTABLE),
                    encoding="utf-8")
    assert _exposure(unit) <= MAX_EXPOSURE


@pytest.mark.timeout(240)
def test_exposure_check_fails_a_unit_without_the_sandbox(tmp_path: Path) -> None:
    text = render_unit((REPO / "systemd" / UNITS[0]).read_text(encoding="utf-8"), EXECUTABLE)
    kept = [line for line in text.splitlines()
            if not line.startswith(("SystemCallFilter=", "CapabilityBoundingSet=", "MemoryDenyWriteExecute=",
                                    "RestrictAddressFamilies=", "ProtectProc=", "PrivateIPC="))]
    unit = tmp_path / UNITS[0]
    unit.write_text("\n".join(kept) + "\n", encoding="utf-8")
    assert _exposure(unit) > MAX_EXPOSURE


@pytest.mark.parametrize("name", UNITS)
def test_units_keep_the_sandbox_the_hardware_needs(name: str) -> None:
    text = (REPO / "systemd" / name).read_text(encoding="utf-8")
    for setting in ("CapabilityBoundingSet=\n", "SystemCallFilter=@system-service", "ProtectProc=invisible",
                    "MemoryDenyWriteExecute=yes", "RemoveIPC=yes", "DevicePolicy=closed", "UMask=0077",
                    "RestrictAddressFamilies=AF_UNIX AF_CAN AF_NETLINK\n", "DeviceAllow=char-ttyUSB rw",
                    "DeviceAllow=char-ttyACM rw", "DeviceAllow=char-video4linux rw", "SystemCallErrorNumber=EPERM"):
        assert setting in text, setting


def test_install_service_into_a_temp_root(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["install-service", "--root", str(tmp_path), "--executable", EXECUTABLE]) == 0
    unit = tmp_path / "etc/systemd/system/huskyloc-nav.service"
    assert f"ExecStart={EXECUTABLE} nav --config /etc/huskyloc/huskyloc.yaml" in unit.read_text()
    assert (tmp_path / "etc/udev/rules.d/99-huskyloc.rules").is_file()
    assert not list(tmp_path.rglob("*.tmp"))  # written atomically: no temporary file left
    # no --config: the shipped simulation config, and it says so
    assert "all-simulated" in capsys.readouterr().err
    config = tmp_path / "etc/huskyloc/huskyloc.yaml"
    config.write_text("# mine\n")
    assert main(["install-service", "--root", str(tmp_path), "--executable", EXECUTABLE]) == 0
    assert config.read_text() == "# mine\n"  # never overwritten
    out = capsys.readouterr()
    assert "systemctl enable --now huskyloc-nav.service" in out.out and "all-simulated" not in out.err
    verify_unit(unit)


def test_install_service_with_a_robot_config_says_nothing_about_simulation(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["install-service", "--root", str(tmp_path), "--executable", EXECUTABLE,
                 "--config", str(REPO / "config" / "husky-a200.yaml")]) == 0
    assert "simulated" not in capsys.readouterr().err
    assert (tmp_path / "etc/huskyloc/huskyloc.yaml").read_text() == \
        (REPO / "config" / "husky-a200.yaml").read_text()


def test_install_service_refuses_a_config_that_does_not_load(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("base:\n  backend: a2000\n")
    root = tmp_path / "root"
    assert main(["install-service", "--root", str(root), "--executable", EXECUTABLE, "--config", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err and not root.exists()


@pytest.mark.parametrize("executable", ["/home/me/huskyloc/.venv/bin/huskyloc", "/root/venv/bin/huskyloc",
                                        "/tmp/venv/bin/python -m huskyloc"])
def test_install_service_refuses_an_executable_the_sandbox_hides(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], executable: str) -> None:
    assert main(["install-service", "--root", str(tmp_path), "--executable", executable]) == 2
    err = capsys.readouterr().err
    assert executable.split()[0] in err and ("ProtectHome=yes" in err or "PrivateTmp=yes" in err)
    assert not (tmp_path / "etc").exists()  # refused before anything was written


def test_a_console_script_whose_interpreter_is_hidden_is_refused(tmp_path: Path) -> None:
    from huskyloc.cli.install_service import check_exec_start

    script = tmp_path / "huskyloc"
    script.write_text("#!/home/me/venv/bin/python\nimport huskyloc\n")
    with pytest.raises(InputError, match=r"/home/me/venv/bin/python.*ProtectHome=yes"):
        check_exec_start([str(script)], "[Service]\nProtectHome=yes\n")
    check_exec_start([str(script)], "[Service]\nProtectHome=read-only\n")  # visible, read-only


def test_install_service_never_writes_through_a_symlink(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    root = tmp_path / "root"
    unit = root / "etc/systemd/system/huskyloc-nav.service"
    unit.parent.mkdir(parents=True)
    unit.symlink_to(victim)
    assert main(["install-service", "--root", str(root), "--executable", EXECUTABLE]) == 2
    assert "symlink" in capsys.readouterr().err
    assert victim.read_text() == "precious\n" and unit.is_symlink()
    assert not (root / "etc/udev").exists()  # all or nothing
