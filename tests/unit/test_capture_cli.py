"""The capture verb's arguments and exit codes, the status line, sd_notify, the systemd unit."""

from __future__ import annotations

import io
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

from helpers.units import verify_unit
from huskyloc.capture.status import Progress, StatusReporter, format_progress
from huskyloc.cli import main
from huskyloc.cli.install_service import render_unit

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "systemd" / "huskyloc-capture.service"
REAL = ["--set", "base.backend=a200", "--set", "beacon.backend=marvelmind", "--set", "camera.backend=v4l2"]


def test_help_lists_the_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["capture", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--mode", "--out", "--samples", "--duration", "--walk", "random-walk", "teleop"):
        assert option in out


@pytest.mark.parametrize("argv", [
    ["capture"],  # --mode is required
    ["capture", "--mode", "fly"],
    ["capture", "--mode", "random-walk", "--samples", "0"],
    ["capture", "--mode", "random-walk", "--duration", "-1"],
    ["capture", "--mode", "random-walk", "--walk", "spiral"],
])
def test_bad_arguments_exit_two(argv: list[str]) -> None:
    assert main(argv) == 2


def test_random_walk_on_hardware_without_a_map_exits_two_before_opening_anything(
        capsys: pytest.CaptureFixture[str]) -> None:
    # the device URLs do not exist: reaching them would be exit 1, not 2
    assert main(["capture", "--mode", "random-walk", *REAL]) == 2
    assert "map.path" in capsys.readouterr().err


def test_a_missing_map_file_exits_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nowhere.yaml"
    assert main(["capture", "--mode", "random-walk", *REAL, "--set", f"map.path={missing}"]) == 2
    assert str(missing) in capsys.readouterr().err


def test_bad_capture_config_names_the_key(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["capture", "--mode", "random-walk", "--set", "capture.trigger_distance_m=0"]) == 2
    assert "capture.trigger_distance_m" in capsys.readouterr().err


# -- status line --------------------------------------------------------------------------------
PROGRESS = Progress(samples=42, target=200, rate_sps=3.46, coverage=0.1234, pose_age_s=0.062,
                    elapsed_s=3725.0, state="straight")


def test_format_progress() -> None:
    assert format_progress(PROGRESS) == ("samples 42/200 |  3.5/s | coverage  12.3% | pose  0.06s | "
                                         "01:02:05 | straight")
    assert "pose  none" in format_progress(Progress(0, None, 0.0, None, None, 0.0, "pose stale"))


class TtyStream(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_tty_status_line_redraws_in_place_and_is_rate_limited() -> None:
    stream = TtyStream()
    reporter = StatusReporter(stream, interval_s=0.5)
    reporter.update(PROGRESS, 0.0)
    reporter.update(PROGRESS, 0.2)  # too soon
    reporter.update(PROGRESS, 0.6)
    text = stream.getvalue()
    assert text.count("\x1b[K") == 2 and text.endswith("\r") and "\n" not in text
    reporter.finish(PROGRESS)
    assert stream.getvalue().endswith("straight\n")


def test_off_a_tty_progress_is_a_structlog_event() -> None:
    reporter = StatusReporter(io.StringIO(), interval_s=0.5)
    with structlog.testing.capture_logs() as logs:
        reporter.update(PROGRESS, 0.0)
        reporter.update(PROGRESS, 1.0)  # off a TTY events are rarer than redraws
    assert [e["event"] for e in logs] == ["capture.progress"]
    assert logs[0]["samples"] == 42 and logs[0]["coverage"] == 0.1234 and logs[0]["pose_age_s"] == 0.062


# -- systemd ------------------------------------------------------------------------------------
@pytest.fixture
def notify_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.5)
    yield path, sock
    sock.close()


@pytest.mark.timeout(120)
def test_capture_tells_systemd_ready_watchdog_status_stopping(
        tmp_path: Path, notify_socket: tuple[str, socket.socket], monkeypatch: pytest.MonkeyPatch) -> None:
    path, sock = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    assert main(["capture", "--mode", "random-walk", "--samples", "5", "--out", str(tmp_path / "ds"),
                 "--set", "camera.width=32", "--set", "camera.height=24"]) == 0
    messages = []
    while True:
        try:
            messages.append(sock.recv(4096).decode())
        except TimeoutError:
            break
    assert messages[0].startswith("READY=1")
    assert any(m == "WATCHDOG=1" for m in messages)
    assert messages[-1].startswith("STOPPING=1") and "samples" in messages[-1]


def test_capture_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    unit = tmp_path / "huskyloc-capture.service"
    unit.write_text(render_unit(UNIT.read_text(encoding="utf-8"), sys.executable), encoding="utf-8")
    verify_unit(unit)


def test_capture_unit_settings() -> None:
    text = UNIT.read_text(encoding="utf-8")
    for setting in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "RestartPreventExitStatus=2 3",
                    "User=huskyloc", "SupplementaryGroups=dialout video", "ProtectSystem=strict",
                    "NoNewPrivileges=yes", "PrivateTmp=yes", "ReadWritePaths=/var/log/huskyloc /var/lib/huskyloc",
                    "--config /etc/huskyloc/huskyloc.yaml", "capture --mode random-walk",
                    "--out /var/lib/huskyloc/", "Conflicts=huskyloc-nav.service"):
        assert setting in text, setting
