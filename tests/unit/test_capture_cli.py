"""The capture verb's arguments and exit codes, the status line, sd_notify, the systemd unit."""

from __future__ import annotations

import io
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import structlog
import yaml

from helpers.disk import FullDisk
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
    for setting in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "RestartPreventExitStatus=2 3 4",
                    "User=huskyloc", "SupplementaryGroups=dialout video", "ProtectSystem=strict",
                    "NoNewPrivileges=yes", "PrivateTmp=yes", "ReadWritePaths=/var/log/huskyloc /var/lib/huskyloc",
                    "--config /etc/huskyloc/huskyloc.yaml", "capture --mode random-walk",
                    "--out /var/lib/huskyloc/", "Conflicts=huskyloc-nav.service"):
        assert setting in text, setting


# -- the output folder: checked before any device opens ------------------------------------------
SIM_SMALL = ["--set", "sim.world=apartment", "--set", "camera.width=32", "--set", "camera.height=24"]


def room_map(tmp_path: Path) -> Path:
    from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap

    grid = np.full((40, 80), FREE, np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED
    return OccupancyMap(grid=grid, resolution_m=0.05, origin=(-1.0, -1.0, 0.0)).save(tmp_path / "room.yaml")


def real_capture(tmp_path: Path, out: Path, *extra: str) -> list[str]:
    """Hardware backends at URLs that do not exist: reaching a device would be exit 1, not 2."""
    return ["capture", "--mode", "random-walk", *REAL, "--set", f"map.path={room_map(tmp_path)}",
            "--out", str(out), *extra]


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("huskyloc ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_out_a_file_or_a_path_under_a_file_exits_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "notes.txt").write_text("x")
    assert main(real_capture(tmp_path, tmp_path / "notes.txt")) == 2
    assert "notes.txt: exists and is not a directory" in one_error_line(capsys.readouterr().err)
    assert main(real_capture(tmp_path, tmp_path / "notes.txt" / "ds")) == 2
    assert "notes.txt is a file, not a directory" in one_error_line(capsys.readouterr().err)
    assert main(real_capture(tmp_path, tmp_path / "x", "--out", "")) == 2
    assert "--out: empty path" in one_error_line(capsys.readouterr().err)


def test_out_a_folder_that_is_not_a_dataset_exits_two_and_stays_untouched(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "photos"
    (folder / "images").mkdir(parents=True)
    (folder / "images/a.jpg").write_bytes(b"somebody's picture")
    assert main(real_capture(tmp_path, folder)) == 2
    assert "not empty and not a dataset" in one_error_line(capsys.readouterr().err)
    assert sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")) == ["images", "images/a.jpg"]


def test_a_dataset_without_its_manifest_exits_two_naming_the_repair(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from huskyloc.dataset import DatasetWriter, Sample

    out = tmp_path / "ds"
    with DatasetWriter(out, mode="teleop", fsync=False) as writer:
        writer.append(Sample(np.zeros((8, 8, 3), np.uint8), 0.0, 0.0, 0.0, t_mono_s=0.0))
    (out / "dataset.yaml").unlink()
    image = (out / "images/000000.jpg").read_bytes()
    assert main(real_capture(tmp_path, out)) == 2
    assert f"`huskyloc dataset check {out} --repair`" in one_error_line(capsys.readouterr().err)
    assert (out / "images/000000.jpg").read_bytes() == image and not (out / "dataset.yaml").exists()


def test_too_little_free_space_exits_four_before_opening_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    assert main(real_capture(tmp_path, out, "--set", "capture.min_free_mb=10000000")) == 4
    assert "capture.min_free_mb is 10000000" in one_error_line(capsys.readouterr().err)
    assert not out.exists()
    assert main(real_capture(tmp_path, out, "--set", "capture.min_free_mb=-1")) == 2


@pytest.mark.timeout(180)
def test_appending_another_world_camera_size_or_pose_frame_exits_two(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    assert main(["sim", "sample", "--world", "apartment", "--samples", "2", "--size", "32x24", "--out", str(out)]) == 0
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != ".lock"}
    capsys.readouterr()
    small = ["--set", "camera.width=32", "--set", "camera.height=24"]
    for extra, message in (
            (small, "world/map: dataset 'apartment', this run 'cabin'"),  # the default world
            (["--set", "sim.world=apartment"], "camera size: dataset 32x24, this run 320x240"),
            ([*SIM_SMALL, "--set", "capture.pose_frame=camera"], "pose frame: dataset 'base', this run 'camera'")):
        assert main(["capture", "--mode", "random-walk", "--samples", "2", "--out", str(out), *extra]) == 2, extra
        assert message in one_error_line(capsys.readouterr().err)
    assert main(["sim", "sample", "--world", "cabin", "--samples", "1", "--size", "32x24", "--out", str(out)]) == 2
    assert "world/map: dataset 'apartment', this run 'cabin'" in one_error_line(capsys.readouterr().err)
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != ".lock"} == before
    assert main(["capture", "--mode", "random-walk", "--samples", "2", "--out", str(out), *SIM_SMALL]) == 0
    assert main(["dataset", "check", str(out)]) == 0


@pytest.mark.timeout(180)
def test_a_full_disk_stops_capture_cleanly_with_exit_four(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from huskyloc import fileio
    from huskyloc.dataset.check import check_dataset

    out = tmp_path / "ds"
    out.mkdir()
    monkeypatch.setattr(fileio, "_os_write", FullDisk(out, after_images=3))
    assert main(["capture", "--mode", "random-walk", "--samples", "50", "--out", str(out), *SIM_SMALL]) == 4
    captured = capsys.readouterr()
    line = one_error_line(captured.err)
    assert line.startswith(f"huskyloc capture: error: {out}/") and line.endswith("no space left on device")
    summary = yaml.safe_load(captured.out)
    rows = (out / "poses.csv").read_text().splitlines()[1:]
    assert summary["stop_reason"] == "disk_full" and summary["duration_s"] > 0
    assert summary["samples"] == len(rows) == len(list((out / "images").iterdir())) <= 3
    assert list(out.rglob("*.tmp")) == []
    monkeypatch.undo()
    # the full disk also kept the session's count out of dataset.yaml; nothing else is wrong
    assert set(check_dataset(out).counts()) <= {"manifest"}
    assert main(["dataset", "check", str(out), "--repair"]) == 0
