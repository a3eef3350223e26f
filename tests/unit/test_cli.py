from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from huskyloc.cli import main


def test_help_exits_zero(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    assert "decode" in capsys.readouterr().out


def test_bad_argument_exits_two() -> None:
    assert main(["no-such-verb"]) == 2


def test_missing_input_file_exits_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nothing.bin"
    assert main(["decode", "marvelmind", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err


def test_import_is_light() -> None:
    code = ("import sys, huskyloc, huskyloc.cli, huskyloc.config;"
            "heavy = [m for m in ('cv2','onnxruntime','mujoco','serial','torch','can') if m in sys.modules];"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_logs_are_json_lines_off_tty() -> None:
    code = ("from huskyloc.logging import configure_logging; import structlog;"
            "configure_logging('info'); structlog.get_logger('t').info('beacon.lock', address=5)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    event = json.loads(out.stderr.strip().splitlines()[-1])
    assert event["event"] == "beacon.lock" and event["address"] == 5 and event["level"] == "info"


def test_stdlib_logging_is_json_lines_too_off_tty() -> None:
    # PyOpenGL, onnxruntime and torch log through the stdlib: their lines must not break the
    # JSON stream (PyOpenGL's "No OpenGL_accelerate module loaded" is quieted altogether)
    code = ("from huskyloc.logging import configure_logging; import logging, structlog;"
            "configure_logging('info');"
            "logging.getLogger('OpenGL.acceleratesupport').info('No OpenGL_accelerate module loaded: %s', 'x');"
            "logging.getLogger('onnxruntime').warning('slow %s', 'provider');"
            "structlog.get_logger('t').info('beacon.lock', address=5)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    events = [json.loads(line) for line in out.stderr.splitlines()]  # every line is JSON
    assert [e["event"] for e in events] == ["slow provider", "beacon.lock"]
    assert events[0]["logger"] == "onnxruntime" and events[0]["level"] == "warning"


def test_an_existing_output_file_may_be_replaced_but_not_one_under_a_file(tmp_path: Path) -> None:
    from huskyloc.cli._common import check_output_dir, check_output_file
    from huskyloc.errors import InputError

    existing = tmp_path / "plot.png"
    existing.write_bytes(b"old")
    assert check_output_file(existing, "--out") == existing  # a second run overwrites its plot
    with pytest.raises(InputError, match="is a file, not a directory"):
        check_output_file(existing / "x.json", "--json")
    with pytest.raises(InputError, match="is a directory"):
        check_output_file(tmp_path, "--out")
    assert check_output_dir(tmp_path / "new", "--out") == tmp_path / "new"
    with pytest.raises(InputError, match="is a file, not a directory"):
        check_output_dir(existing, "--out")
