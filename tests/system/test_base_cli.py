"""``huskyloc base check`` end to end against the fake A200 MCU on a pty, and a recording of
the fake's output through ``huskyloc decode horizon``."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.fake.husky_a200 import FakeA200
from helpers import renew_until
from huskyloc.cli import main

pytestmark = pytest.mark.timeout(30)



@pytest.fixture
def mcu(tmp_path: Path) -> Iterator[FakeA200]:
    with FakeA200(link_path=tmp_path / "husky", record_tx=True) as fake:
        yield fake


def check(mcu: FakeA200, *extra: str) -> list[str]:
    return ["base", "check", "--set", "base.backend=a200", "--set", f"base.a200.url={mcu.path}", *extra]


def test_base_check_reports_and_drives_nothing(mcu: FakeA200, capsys: pytest.CaptureFixture[str]) -> None:
    mcu.estop = True
    assert main(check(mcu, "--json")) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["answered"] and report["info"]["model"] == "A200" and report["info"]["serial"] == 4242
    assert report["status"]["battery_v"] == pytest.approx(25.6)
    assert report["status"]["estop"] is True and report["status"]["estop_latched"] is True
    assert report["odometry"]["age_s"] < 1.0
    assert mcu.wheel_commands() and all(c.left_mps == c.right_mps == 0.0 for _, c in mcu.wheel_commands())
    assert not mcu.subscriptions  # unsubscribed on close


def test_base_check_text(mcu: FakeA200, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(check(mcu)) == 0
    out = capsys.readouterr().out
    assert "Husky A200-4242" in out and "25.60 V" in out and "estop=no" in out and "odometry:" in out
    # no e-stop here, so nothing but the check itself keeps the wheels at zero
    assert mcu.wheel_commands() and all(c.left_mps == c.right_mps == 0.0 for _, c in mcu.wheel_commands())


def test_base_check_fails_when_nothing_answers(mcu: FakeA200, capsys: pytest.CaptureFixture[str]) -> None:
    mcu.faults.silent = True
    assert main(check(mcu, "--set", "base.a200.connect_timeout_s=0.6")) == 1
    assert "no Husky A200 answering" in capsys.readouterr().err


def test_bad_config_value_exits_two(mcu: FakeA200, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(check(mcu, "--set", "base.a200.safety_hz=0")) == 2
    assert "base.a200.safety_hz" in capsys.readouterr().err


def test_recorded_mcu_stream_decodes(mcu: FakeA200, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from drivers.husky.a200 import A200Base

    with A200Base(mcu.path) as base:
        # until an encoder report of motion came back
        renew_until(lambda: base.set_velocity(0.3, 0.0), lambda: base.odometry().x_m > 0.01, 15.0, 0.05)
    capture = tmp_path / "mcu.bin"
    capture.write_bytes(bytes(mcu.tx_bytes))
    capsys.readouterr()
    assert main(["decode", "horizon", str(capture)]) == 0
    captured = capsys.readouterr()
    records = [json.loads(line) for line in captured.out.splitlines()]
    names = {r["name"] for r in records}
    assert {"ACK", "DATA_ENCODER", "DATA_SAFETY_SYSTEM", "DATA_PLATFORM_INFO", "DATA_SYSTEM_STATUS"} <= names
    assert max(r["travel_m"][0] for r in records if r["name"] == "DATA_ENCODER") > 0.0
    summary = json.loads(captured.err.strip().splitlines()[-1])
    assert summary["skipped_bytes"] == 0 and summary["frames"] == len(records)


def test_example_robot_config_checks_against_the_fake(mcu: FakeA200, capsys: pytest.CaptureFixture[str]) -> None:
    repo = Path(__file__).resolve().parents[2]
    args = ["base", "check", "--config", str(repo / "config/husky-a200.yaml"), "--set", f"base.a200.url={mcu.path}",
            "--json"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["info"]["backend"] == "a200"
