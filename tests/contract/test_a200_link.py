"""A200-specific behaviour of the real driver against the fake MCU on a pty: start-up order,
subscriptions, ACK retries and NAKs, line faults, encoder rollover, reconnect hygiene."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from drivers.errors import DeviceTimeoutError, DeviceUnavailableError
from drivers.fake.husky_a200 import FakeA200
from drivers.husky.a200 import A200Base, A200Settings
from drivers.husky.horizon_link import HorizonNakError
from drivers.husky.horizon_messages import (
    AckResult,
    DiffWheelSpeeds,
    MaxAccel,
    MaxSpeed,
    MessageType,
    Request,
    decode_host_frame,
)
from drivers.types import VelocityCommand
from helpers import renew_until, wait_until

pytestmark = pytest.mark.timeout(30)

FAST = {"reconnect_backoff_s": 0.1, "reconnect_backoff_max_s": 0.3, "silence_timeout_s": 0.5,
        "connect_timeout_s": 3.0}


@pytest.fixture
def mcu(tmp_path: Path) -> Iterator[FakeA200]:
    with FakeA200(link_path=tmp_path / "husky") as fake:
        yield fake


@pytest.fixture
def open_base(mcu: FakeA200) -> Iterator[Callable[..., A200Base]]:
    opened: list[A200Base] = []

    def make(fake: FakeA200 | None = None, **overrides: Any) -> A200Base:
        base = A200Base((fake or mcu).path, A200Settings(**{**FAST, **overrides}))
        opened.append(base)
        return base

    yield make
    for base in opened:
        base.close()



def test_startup_sequence_and_subscriptions(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base(encoder_hz=40, safety_hz=5, status_hz=2)
    first = [decode_host_frame(f) for _, f in mcu.host_frames()[:9]]
    assert first[:5] == [MaxAccel(5.0, 5.0), MaxSpeed(1.0, 1.0), Request(MessageType.DATA_ENCODER, 0),
                         Request(MessageType.DATA_PLATFORM_INFO, 0), Request(MessageType.DATA_FIRMWARE_INFO, 0)]
    assert mcu.subscriptions == {MessageType.DATA_ENCODER: 40.0, MessageType.DATA_SAFETY_SYSTEM: 5.0,
                                 MessageType.DATA_SYSTEM_STATUS: 2.0, MessageType.DATA_POWER_SYSTEM: 2.0}
    assert base.info()["hardware_id"] == "Husky A200-4242" and base.info()["firmware"] == "1.2"
    assert wait_until(lambda: base.power is not None and base.system_status is not None)
    base.close()
    assert mcu.subscriptions == {}  # unsubscribed on close


def test_wheel_frame_applies_limits_and_keeps_the_ratio(open_base: Callable[..., A200Base]) -> None:
    base = open_base(max_speed_mps=0.8, max_accel_mps2=2.0, max_linear_mps=1.0, max_angular_radps=2.0)
    frame = base.wheel_frame(VelocityCommand(3.0, 0.5))  # linear clamped to 1.0, then sides saturated
    wheels = DiffWheelSpeeds.decode(frame.payload)
    unsaturated_left, unsaturated_right = 1.0 - 0.5 * 0.555 * 1.875 / 2, 1.0 + 0.5 * 0.555 * 1.875 / 2
    assert wheels.right_mps == pytest.approx(0.8, abs=0.01)
    assert wheels.left_mps == pytest.approx(0.8 * unsaturated_left / unsaturated_right, abs=0.011)
    assert wheels.left_accel_mps2 == wheels.right_accel_mps2 == 2.0


def test_dropped_acks_are_retried_then_reported(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base(ack_timeout_s=0.05, ack_retries=3)
    probe = MaxSpeed(0.9, 0.9).frame()
    mcu.faults.drop_acks = True
    retransmits = base.link.counters.retransmits
    with pytest.raises(DeviceTimeoutError, match="unacknowledged after 4 transmissions"):
        base.link.send(probe)
    assert sum(1 for _, f in mcu.host_frames() if f == probe) == 4
    assert base.link.counters.retransmits - retransmits >= 3
    mcu.faults.drop_acks = False
    base.link.send(probe)


def test_late_ack_is_accepted_after_a_retransmit(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base(ack_timeout_s=0.1)
    mcu.faults.ack_delay_s = 0.15
    before = base.link.counters.retransmits
    base.link.send(MaxSpeed(0.9, 0.9).frame())
    assert base.link.counters.retransmits > before


def test_naks_raise_and_bad_subscription_refuses_startup(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base()
    with pytest.raises(HorizonNakError) as caught:
        base.link.send(Request(0x8600, 0).frame())  # orientation: not an A200 message
    assert caught.value.result == AckResult.BAD_TYPE
    with pytest.raises(HorizonNakError, match="FREQUENCY_TOO_HIGH"):
        base.link.request(MessageType.DATA_ENCODER, 500)
    base.close()  # one driver per port
    with pytest.raises(DeviceUnavailableError, match="refused"):
        open_base(encoder_hz=500)


def test_missing_port_fails_fast(tmp_path: Path) -> None:
    started_s = time.monotonic()
    with pytest.raises(DeviceUnavailableError, match="no Husky A200 answering"):
        A200Base(str(tmp_path / "absent"), A200Settings(connect_timeout_s=0.3, reconnect_backoff_s=0.1))
    assert time.monotonic() - started_s < 3.0


@pytest.mark.parametrize("fault", ["garbage", "byte_at_a_time", "data_before_ack", "duplicate_acks"])
def test_line_faults_are_survived(mcu: FakeA200, open_base: Callable[..., A200Base], fault: str) -> None:
    setattr(mcu.faults, fault, True)
    base = open_base()
    since_s = time.monotonic()
    base.set_velocity(0.3, 0.0)
    assert mcu.wait_for_command(lambda c: c.left_mps > 0, 2.0, since_s=since_s) is not None
    assert wait_until(lambda: base.status().connected and base.odometry_fresh(0.2))
    if fault == "garbage":
        assert base.link.parser.counters.skipped_bytes > 0
    if fault == "duplicate_acks":
        assert base.link.counters.stray_acks > 0


def test_corrupted_crcs_read_as_silence_then_recover(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base()
    mcu.faults.corrupt_crc = True
    assert wait_until(lambda: not base.status().connected)
    assert base.link.parser.counters.bad_crc > 0
    mcu.faults.corrupt_crc = False
    assert wait_until(lambda: base.status().connected and base.odometry_fresh(0.2), timeout_s=5.0)


def test_encoder_rollover_is_seamless(tmp_path: Path, open_base: Callable[..., A200Base]) -> None:
    with FakeA200(link_path=tmp_path / "wrap", initial_travel_mm=(2**31 - 150, 2**31 - 150)) as near_wrap:
        base = open_base(near_wrap)
        # drive until far enough, however slow the machine
        renew_until(lambda: base.set_velocity(0.5, 0.0), lambda: base.odometry().x_m > 0.25, 15.0, 0.05)
        base.stop()
        assert wait_until(lambda: near_wrap.travel_m[0] < 0, 10.0)  # the i32 wrapped on the wire
        odom = base.odometry()
        assert odom.x_m > 0.2 and abs(odom.yaw_rad) < 0.05
        assert "encoder_jumps" not in " ".join(base.status().faults)
        base.close()


def test_after_reconnect_zero_goes_out_first(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base()
    mcu.unplug()
    assert wait_until(lambda: not base.status().connected)
    mcu.replug()
    back_s = time.monotonic()

    def moving() -> bool:
        return any(c.left_mps > 0 for _, c in mcu.wheel_commands(back_s))

    # a caller's loop, renewing its command
    assert renew_until(lambda: base.set_velocity(0.3, 0.0), moving, 15.0, 0.01)
    first = mcu.wheel_commands(back_s)[0][1]
    assert first.left_mps == first.right_mps == 0.0
    assert base.reconnects == 1


def test_fake_mcu_watchdog_estop_and_pluggable_motion(tmp_path: Path) -> None:
    """The fake's own safety model, seen through a custom motion callback (the sim's hook)."""
    import serial

    from drivers.fake.a200_plant import WheelMotion, WheelTarget

    targets: list[WheelTarget] = []

    def motion(target: WheelTarget, dt_s: float) -> WheelMotion:
        targets.append(target)
        return WheelMotion(target.left_mps * dt_s, target.right_mps * dt_s, target.left_mps, target.right_mps)

    with FakeA200(link_path=tmp_path / "mcu", motion=motion, watchdog_s=1.0) as fake:
        port = serial.serial_for_url(fake.path, baudrate=115200, timeout=0.1)
        try:
            assert fake.safety_flags & 0x0001  # TIMEOUT until the first command
            port.write(DiffWheelSpeeds(0.4, 0.2, 1.0, 1.0).frame().encode())
            assert wait_until(lambda: targets and targets[-1].left_mps == 0.4)
            assert targets[-1].right_mps == 0.2 and targets[-1].accel_mps2 == 1.0
            assert not fake.safety_flags & 0x0001
            fake.estop = True
            assert wait_until(lambda: targets[-1].left_mps == 0.0)
            assert fake.safety_flags & 0x0008
            fake.estop = False  # not buffered: the latest command applies again (spec §6.6)
            assert wait_until(lambda: targets[-1].left_mps == 0.4)
            assert wait_until(lambda: targets[-1].left_mps == 0.0, timeout_s=3.0)  # its watchdog fired
            assert fake.safety_flags & 0x0001
            assert fake.travel_m[0] > 0.0 and fake.travel_m[0] == pytest.approx(2 * fake.travel_m[1], abs=0.003)
        finally:
            port.close()


def test_safety_bits_reach_status_and_lockout_latches(mcu: FakeA200, open_base: Callable[..., A200Base]) -> None:
    base = open_base()
    mcu.no_battery = mcu.current_limit = True
    assert wait_until(lambda: base.status().no_battery and base.status().current_limit)
    assert not base.estop_latched  # warnings, not stops
    mcu.lockout = True
    assert wait_until(lambda: base.estop_latched)
    status = base.status()
    assert status.lockout and not status.estop and base.estop_reason == "mcu lockout" and not status.ok_to_move
    assert {"mcu_lockout", "mcu_no_battery", "mcu_current_limit"} <= set(status.faults)
    assert status.battery_v == pytest.approx(25.6) and len(status.temperatures_c) == 4


def test_forgotten_close_still_zeroes_at_exit(mcu: FakeA200) -> None:
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    code = ("import sys, time, structlog\n"
            "structlog.configure(logger_factory=structlog.PrintLoggerFactory(file=sys.stderr))\n"
            "from drivers.husky.a200 import A200Base\n"
            f"base = A200Base({mcu.path!r}, cmd_timeout_s=5.0)\n"
            "base.set_velocity(0.4, 0.0)\n"
            "time.sleep(0.3)\n")  # and falls off the end without close()
    done = subprocess.run([sys.executable, "-c", code], cwd=repo, capture_output=True, text=True, timeout=20,
                          env={"PYTHONPATH": str(repo), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    commands = mcu.wheel_commands()
    assert any(c.left_mps > 0 for _, c in commands) and commands[-1][1].left_mps == 0.0
