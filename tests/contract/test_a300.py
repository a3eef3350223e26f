"""The real A300 driver against fake Lynx controllers on python-can's ``virtual`` bus, and —
with ``-m hardware --can-channel vcan0`` — against a real A300 (robot on blocks: the motion
tests turn the wheels slowly for under a second).

A second bus connection (the sniffer) records what the driver puts on the wire, so every
assertion about commands is about frames on the bus, not about the driver's internals.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import pytest

from drivers.errors import DeviceUnavailableError
from drivers.fake.lynx import FakeLynx
from drivers.husky.a300 import A300Base, A300Params
from drivers.husky.lynx import LynxApi, ProtectionState, VelocityDemand, can_id, decode, encode
from helpers import reap, renew_until, wait_until
from helpers.lynx_bus import LynxRecorder

pytestmark = pytest.mark.timeout(30)

R_M = 0.1625
TRACK_M = 0.562 * 1.75
RATE_HZ = 50.0
CMD_TIMEOUT_S = 0.25
FEEDBACK_TIMEOUT_S = 0.3
NODES = (101, 102, 103, 104)
_channels = itertools.count()


@dataclass
class Rig:
    base: A300Base
    sniffer: LynxRecorder
    lynx: FakeLynx | None
    speed_mps: float  # small on hardware

    def drive(self, linear_mps: float, angular_radps: float, duration_s: float) -> None:
        end_s = time.monotonic() + duration_s
        while time.monotonic() < end_s:
            self.base.set_velocity(linear_mps, angular_radps)
            time.sleep(0.04)

    def drive_until(self, linear_mps: float, angular_radps: float, done: Callable[[], bool],
                    timeout_s: float = 15.0) -> bool:
        """Keep renewing the command until ``done()``; False if it never came."""
        return renew_until(lambda: self.base.set_velocity(linear_mps, angular_radps), done, timeout_s, 0.04)


def _open(interface: str, channel: str, lynx: FakeLynx | None, speed_mps: float) -> Iterator[Rig]:
    sniffer = LynxRecorder(interface, channel)
    params = A300Params(command_rate_hz=RATE_HZ, feedback_timeout_s=FEEDBACK_TIMEOUT_S, reconnect_backoff_s=0.1)
    base = A300Base(interface, channel, params=params, cmd_timeout_s=CMD_TIMEOUT_S)
    try:
        assert wait_until(lambda: base.status().connected), base.status()
        yield Rig(base, sniffer, lynx, speed_mps)
    finally:
        base.close()
        sniffer.close()
        if lynx is not None:
            lynx.close()


@pytest.fixture
def channel() -> str:
    return f"a300-test-{next(_channels)}"


@pytest.fixture
def fake_rig(channel: str) -> Iterator[Rig]:
    lynx = FakeLynx(channel, watchdog_s=0.5).start()
    yield from _open("virtual", channel, lynx, 0.4)


@pytest.fixture(params=["fake", pytest.param("hardware", marks=pytest.mark.hardware)])
def rig(request: pytest.FixtureRequest, channel: str) -> Iterator[Rig]:
    if request.param == "fake":
        lynx = FakeLynx(channel, watchdog_s=0.5).start()
        yield from _open("virtual", channel, lynx, 0.4)
        return
    can_channel = request.config.getoption("--can-channel")
    if can_channel is None or "hardware" not in (request.config.option.markexpr or ""):
        pytest.skip("real A300: give -m hardware --can-channel vcan0")
    yield from _open("socketcan", str(can_channel), None, 0.05)


# -- both backends (hardware: zero demands only) -------------------------------------------------
def test_idle_frames_on_the_bus_are_lynx_frames(rig: Rig) -> None:
    """Zero demands to every node, 29-bit IDs ``api << 7 | node``, float32 +0.0 (never -0.0
    for the reversed side), and the system-protection broadcast."""
    t0 = time.monotonic()
    time.sleep(0.3)
    recent = rig.sniffer.messages()[-8:]
    assert {decode(m).node_id for m in recent} == set(NODES)
    for message in recent:
        assert message.is_extended_id and message.dlc == 4 and bytes(message.data) == bytes(4)
        assert message.arbitration_id == can_id(LynxApi.VELOCITY_DEMAND, decode(message).node_id)
    assert rig.sniffer.demands_since(t0)
    assert {f.node_id for _, f in rig.sniffer.protection} == set(NODES)
    assert all(encode(f).arbitration_id == can_id(LynxApi.PROTECTION_SYSTEM_STATE, f.node_id)
               for _, f in rig.sniffer.protection)


def test_feedback_gives_connected_status_and_fresh_odometry(rig: Rig) -> None:
    assert wait_until(lambda: all(w.firmware is not None for w in rig.base.wheels()), 10.0)
    status = rig.base.status()
    assert status.connected and status.ok_to_move, status
    assert status.battery_v is not None and status.battery_v > 10.0
    assert len(status.temperatures_c) == 12
    assert wait_until(lambda: rig.base.odometry_fresh(FEEDBACK_TIMEOUT_S) is not None, 10.0)
    info = rig.base.info()
    assert info["backend"] == "a300" and "firmware" in str(info["lynx_101"])


# -- fake only: fault injection and exact comparisons --------------------------------------------
def _lynx(rig: Rig) -> FakeLynx:
    assert rig.lynx is not None
    return rig.lynx


def _travel_m(lynx: FakeLynx) -> tuple[float, float]:
    left = (lynx.travel_rad(101) + lynx.travel_rad(102)) / 2 * R_M
    right = -(lynx.travel_rad(103) + lynx.travel_rad(104)) / 2 * R_M
    return left, right


def _settle(rig: Rig) -> None:
    rig.base.stop()
    lynx = _lynx(rig)
    assert wait_until(lambda: all(lynx.velocity(n) == 0.0 for n in NODES), 10.0)
    # the last zero-speed feedback reaches the driver (waited for: the machine may be loaded)
    assert wait_until(lambda: (odom := rig.base.odometry()).linear_mps == 0.0 and odom.angular_radps == 0.0, 10.0)


def test_odometry_follows_the_wheels(fake_rig: Rig) -> None:
    lynx = _lynx(fake_rig)
    base = fake_rig.base
    assert fake_rig.drive_until(0.4, 0.0, lambda: abs(base.odometry().linear_mps - 0.4) <= 0.01)  # at speed
    assert fake_rig.drive_until(0.4, 0.0, lambda: base.odometry().x_m > 0.3)
    _settle(fake_rig)
    left, right = _travel_m(lynx)
    odom = fake_rig.base.odometry()
    assert odom.x_m == pytest.approx((left + right) / 2, abs=0.02)
    assert abs(odom.y_m) < 0.01 and abs(odom.yaw_rad) < 0.02
    assert fake_rig.drive_until(0.0, 0.8, lambda: abs(base.odometry().angular_radps - 0.8) <= 0.02)
    assert fake_rig.drive_until(0.0, 0.8, lambda: base.odometry().yaw_rad > 0.5)
    _settle(fake_rig)
    left2, right2 = _travel_m(lynx)
    turned = ((right2 - right) - (left2 - left)) / TRACK_M
    assert turned > 0.4
    assert fake_rig.base.odometry().yaw_rad == pytest.approx(turned, abs=0.03)


def test_demand_values_carry_the_joint_directions(fake_rig: Rig) -> None:
    fake_rig.drive(0.4, 0.0, 0.4)
    wheel = 0.4 / R_M
    assert fake_rig.sniffer.latest() == pytest.approx({101: wheel, 102: wheel, 103: -wheel, 104: -wheel}, rel=1e-6)
    fake_rig.drive(0.0, 1.2, 0.4)  # counter-clockwise: left back, right forward (mounted reversed)
    turn = -(1.2 * TRACK_M / 2) / R_M
    assert fake_rig.sniffer.latest() == pytest.approx(dict.fromkeys(NODES, turn), rel=1e-6)
    assert all(lynx_v == pytest.approx(turn, rel=1e-6) for lynx_v in map(_lynx(fake_rig).demand, NODES))


def test_speeding_up_is_ramped_and_stopping_is_immediate(fake_rig: Rig) -> None:
    t0 = time.monotonic()
    fake_rig.drive(0.4, 0.0, 0.4)  # 4 m/s^2: 0.1 s to reach 0.4 m/s
    ramp = [v * R_M for _, v in fake_rig.sniffer.demands_since(t0, 101) if v != 0.0]
    assert 0.0 < ramp[0] < 0.25 and ramp[-1] == pytest.approx(0.4, rel=1e-6)
    assert all(b >= a for a, b in itertools.pairwise(ramp))
    t_stop = time.monotonic()
    fake_rig.base.stop()
    assert wait_until(lambda: any(v == 0.0 for _, v in fake_rig.sniffer.demands_since(t_stop, 101)), 10.0)
    after = {round(v * R_M, 6) for _, v in fake_rig.sniffer.demands_since(t_stop, 101)}
    assert after <= {0.4, 0.0} and 0.0 in after  # no ramp down: full speed in flight, then zero


def test_estop_reasserted_after_release_latches_again(fake_rig: Rig) -> None:
    lynx, base = _lynx(fake_rig), fake_rig.base
    lynx.set_estop(True)
    assert wait_until(lambda: base.estop_latched)
    base.release_estop()
    assert wait_until(lambda: base.estop_latched, 10.0), "still pressed: latched again"


def test_protection_states_throttle_report_and_latch(fake_rig: Rig) -> None:
    lynx, base = _lynx(fake_rig), fake_rig.base
    lynx.set_protection(102, ProtectionState.THROTTLED)
    assert wait_until(lambda: base.status().current_limit)
    assert not base.estop_latched
    assert wait_until(lambda: lynx.system_protection == ProtectionState.THROTTLED, 10.0), "broadcast on change"
    lynx.set_protection(103, ProtectionState.OVERHEATED)
    assert wait_until(lambda: base.estop_latched)
    assert "103" in (base.estop_reason or "") and "OVERHEATED" in (base.estop_reason or "")
    assert wait_until(lambda: lynx.system_protection == ProtectionState.OVERHEATED, 10.0)
    lynx.set_protection(102, ProtectionState.NORMAL)
    lynx.set_protection(103, ProtectionState.NORMAL)
    assert wait_until(lambda: lynx.system_protection == ProtectionState.NORMAL, 10.0)
    base.release_estop()
    lynx.set_error_flags(104, 0x4)
    assert wait_until(lambda: base.estop_latched)
    assert "error flags 0x00000004" in (base.estop_reason or "")


def test_silence_reads_disconnected_and_stale_then_recovers(fake_rig: Rig) -> None:
    lynx, base = _lynx(fake_rig), fake_rig.base
    fake_rig.drive(0.4, 0.0, 0.3)
    lynx.set_silent(True)
    assert wait_until(lambda: not base.status().connected, 10.0)
    noticed_s = time.monotonic()
    stale_t = base.odometry().t_mono_s
    assert stale_t < noticed_s  # the last feedback's time (and it stays so, below), not "now"
    assert any("no feedback" in f for f in base.status().faults)
    time.sleep(0.2)
    assert base.odometry().t_mono_s == stale_t, "a silent base keeps the old odometry time"
    assert base.odometry_fresh(FEEDBACK_TIMEOUT_S) is None
    assert wait_until(lambda: fake_rig.sniffer.demands_since(noticed_s + 0.1), 10.0), "the pump keeps sending"
    pose_before = base.odometry()
    lynx.set_silent(False)
    assert wait_until(lambda: base.status().connected and base.odometry_fresh(FEEDBACK_TIMEOUT_S) is not None,
                      10.0)
    # the silent time is not integrated: the pose moves only by what was measured since
    assert abs(base.odometry().x_m - pose_before.x_m) < 0.05


def test_one_silent_node_is_a_fault_but_odometry_continues(fake_rig: Rig) -> None:
    lynx, base = _lynx(fake_rig), fake_rig.base
    lynx.set_silent(True, [103])
    assert wait_until(lambda: not base.status().connected, 10.0)
    assert any("103" in f and "no feedback" in f for f in base.status().faults)
    assert wait_until(lambda: base.odometry_fresh(FEEDBACK_TIMEOUT_S) is not None, 10.0)


def test_dropped_frames_are_tolerated(fake_rig: Rig) -> None:
    lynx = _lynx(fake_rig)
    lynx.set_drop_probability(0.2)
    fake_rig.drive(0.4, 0.0, 0.8)
    assert fake_rig.base.status().connected
    _settle(fake_rig)
    left, right = _travel_m(lynx)
    assert fake_rig.base.odometry().x_m == pytest.approx((left + right) / 2, rel=0.1)


def test_lost_interface_is_reopened(fake_rig: Rig) -> None:
    base = fake_rig.base
    bus = base.link.bus
    assert bus is not None
    bus.shutdown()  # what a vanished socketcan interface looks like to the reader: errors
    assert wait_until(lambda: base.bus_errors >= 1, 1.0)
    assert wait_until(lambda: base.link.bus is not None and base.status().connected, 3.0)
    t0 = time.monotonic()
    assert wait_until(lambda: len(fake_rig.sniffer.demands_since(t0, 101)) >= 3, 1.0)


def test_another_host_sending_demands_is_reported(fake_rig: Rig, channel: str) -> None:
    with can.Bus(interface="virtual", channel=channel) as intruder:
        intruder.send(encode(VelocityDemand(101, 1.0)))
        assert wait_until(lambda: any("another host" in f for f in fake_rig.base.status().faults), 1.0)


def test_config_builder_opens_the_a300(channel: str) -> None:
    from huskyloc.config import load_config
    from huskyloc.devices import open_devices

    config = load_config("config/husky-a300.yaml", [
        "base.a300.interface=virtual", f"base.a300.channel={channel}"])
    with FakeLynx(channel) as lynx, open_devices(config, beacon=False, camera=False) as devices:
        assert isinstance(devices.base, A300Base)
        assert devices.base.params.command_rate_hz == 50.0
        assert wait_until(lambda: devices.base is not None and devices.base.status().connected)
        devices.base.set_velocity(0.3, 0.0)
        assert wait_until(lambda: lynx.demand(101) > 0.0, 1.0)
    assert lynx.demand(101) == 0.0  # closing the devices zeroed the base


def test_base_check_cli_reports_the_a300(channel: str, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from huskyloc.cli import main

    argv = ["base", "check", "--config", "config/husky-a300.yaml", "--json",
            "--set", "base.a300.interface=virtual", "--set", f"base.a300.channel={channel}"]
    with FakeLynx(channel) as lynx:
        lynx.set_warning_flags(102, 0x10)
        assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["answered"] and report["info"]["backend"] == "a300"
    assert report["status"]["battery_v"] == pytest.approx(25.2, abs=0.01)
    assert "lynx 102 (front_left_wheel_joint): warning flags 0x00000010" in report["status"]["faults"]
    nobody = [*argv[:-4], "--set", "base.a300.interface=virtual", "--set", "base.a300.channel=nobody",
              "--set", "base.a300.connect_timeout_s=0.2"]
    assert main(nobody) == 1  # no controllers answer: a device error, exit 1


def test_start_up_fails_naming_the_nodes_that_do_not_answer(channel: str) -> None:
    params = A300Params(connect_timeout_s=0.3)
    with FakeLynx(channel, node_ids=(101, 102, 103)), pytest.raises(DeviceUnavailableError, match=r"node\(s\) 104 "):
        A300Base("virtual", channel, params=params)
    with pytest.raises(DeviceUnavailableError, match="cannot open CAN bus"):
        A300Base("no-such-interface", "x", params=params)


def test_estop_pressed_before_start_is_latched_when_the_constructor_returns(channel: str) -> None:
    with FakeLynx(channel) as lynx:
        lynx.set_estop(True)
        with A300Base("virtual", channel) as base:
            assert base.estop_latched and "e-stop" in (base.estop_reason or "")


SIGTERM_CHILD = """
import json, signal, sys, time
import structlog
structlog.configure(logger_factory=structlog.PrintLoggerFactory(file=sys.stderr))
from drivers.fake.lynx import FakeLynx
from drivers.husky.a300 import A300Base
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # what every huskyloc daemon installs
with FakeLynx("sigterm") as lynx:
    try:
        with A300Base("virtual", "sigterm", cmd_timeout_s=0.25) as base:
            while True:
                base.set_velocity(0.4, 0.0)
                if lynx.demand(101) > 0.0:
                    print("driving", flush=True)
                time.sleep(0.05)
    finally:
        # the zeros close() sent may still be on the in-process bus on a loaded machine: give
        # the fake nodes time to take them (a base that sent none still reads non-zero)
        deadline = time.monotonic() + 5.0
        while any(lynx.demand(n) != 0.0 for n in (101, 102, 103, 104)) and time.monotonic() < deadline:
            time.sleep(0.01)
        print(json.dumps({n: v for _, n, v in lynx.demand_log}), flush=True)
"""


@pytest.mark.timeout(60)
def test_sigterm_sends_zero() -> None:
    """python-can virtual is in-process, so the child runs the fake nodes too and reports the
    last demand each node received after the signal."""
    import json
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    child = subprocess.Popen([sys.executable, "-c", SIGTERM_CHILD], cwd=repo, stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONPATH": str(repo)})
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "driving"
        child.send_signal(signal.SIGTERM)
        out, _ = child.communicate(timeout=10)
    finally:
        reap(child)
    assert child.returncode == 0
    last = json.loads(out.strip().splitlines()[-1])
    assert last == {str(n): 0.0 for n in NODES}
