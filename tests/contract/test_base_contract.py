"""The Base contract (DESIGN.md §3, §8), one suite for every backend (see conftest.py).

Timing assertions are deliberately loose (the machine is shared and a pty ignores baud rate):
they check that something happens within a bound several cycles wide, never how fast.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
import textwrap
import time
from typing import TYPE_CHECKING

import pytest

from drivers.errors import EStopLatchedError
from helpers import reap

if TYPE_CHECKING:
    from conftest import BaseRig, FakeHandle, WireCommand

pytestmark = pytest.mark.timeout(30)

SLACK_S = 0.25  # scheduling slack on a loaded machine


def nonzero(command: WireCommand) -> bool:
    return not command.is_zero


def zero(command: WireCommand) -> bool:
    return command.is_zero


def drive(rig: BaseRig, linear_mps: float, angular_radps: float, duration_s: float) -> None:
    """Keep renewing a command (as a caller's control loop does) for ``duration_s``."""
    end_s = time.monotonic() + duration_s
    while time.monotonic() < end_s:
        rig.base.set_velocity(linear_mps, angular_radps)
        time.sleep(0.05)


def test_answers_with_status_info_and_fresh_odometry(base_rig: BaseRig) -> None:
    status = base_rig.base.status()
    assert status.connected and not status.estop_latched
    assert base_rig.base.info()["backend"]
    deadline_s = time.monotonic() + 2.0
    while base_rig.base.odometry_fresh(0.5) is None and time.monotonic() < deadline_s:
        time.sleep(0.02)
    assert base_rig.base.odometry_fresh(0.5) is not None
    base_rig.base.stop()  # always allowed, drives nothing


def test_command_reaches_the_wire_with_the_right_signs(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base_rig.base.set_velocity(0.5, 0.0)
    forward = fake.wait_for_wire(nonzero, 1.0)
    assert forward is not None and forward.left_mps == pytest.approx(0.5, abs=0.011)
    assert forward.right_mps == pytest.approx(0.5, abs=0.011)
    base_rig.base.set_velocity(0.0, 1.0)
    turn = fake.wait_for_wire(lambda c: c.right_mps != c.left_mps, 1.0)
    assert turn is not None and turn.right_mps > 0 > turn.left_mps  # counter-clockwise


def test_limits_are_applied(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base_rig.base.set_velocity(5.0, 3.0)
    command = fake.wait_for_wire(nonzero, 1.0)
    assert command is not None
    assert max(abs(command.left_mps), abs(command.right_mps)) <= fake.max_wheel_mps + 1e-9
    assert command.right_mps > command.left_mps  # still a left turn, only slower


def test_command_is_resent_at_10hz_or_more_even_when_idle(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    start_s = time.monotonic()
    time.sleep(1.0)
    idle = [c for c in fake.wire_commands(start_s) if c.t_s <= start_s + 1.0]
    assert len(idle) >= 7 and all(c.is_zero for c in idle)  # zeros keep flowing (spec §6.6)
    gaps = [b.t_s - a.t_s for a, b in itertools.pairwise(idle)]
    assert max(gaps) < 0.1 + SLACK_S


def test_silent_caller_is_zeroed_within_the_next_cycle(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    sent_s = time.monotonic()
    base_rig.base.set_velocity(0.4, 0.0)
    first = fake.wait_for_wire(nonzero, 1.0, since_s=sent_s)
    assert first is not None
    stopped = fake.wait_for_wire(zero, base_rig.cmd_timeout_s + 1.0, since_s=first.t_s)
    assert stopped is not None
    # held until the timeout (re-sent meanwhile), zero within one cycle after it
    assert stopped.t_s - sent_s >= base_rig.cmd_timeout_s - base_rig.cycle_s
    assert stopped.t_s - sent_s <= base_rig.cmd_timeout_s + base_rig.cycle_s + SLACK_S
    held = [c for c in fake.wire_commands(first.t_s) if c.t_s < stopped.t_s]
    assert len(held) >= 2 and all(not c.is_zero for c in held)


def test_close_sends_zero(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base_rig.base.set_velocity(0.5, 0.0)
    assert fake.wait_for_wire(nonzero, 1.0) is not None
    closing_s = time.monotonic()
    base_rig.base.close()
    after = fake.wire_commands(closing_s)
    assert after and after[-1].is_zero
    base_rig.base.close()  # idempotent


def test_exception_in_the_with_block_sends_zero(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    with pytest.raises(RuntimeError, match="planner crashed"), base_rig.base as base:
        base.set_velocity(0.5, 0.0)
        assert fake.wait_for_wire(nonzero, 1.0) is not None
        raise RuntimeError("planner crashed")
    assert fake.wire_commands()[-1].is_zero


CHILD = """
import signal, sys, time
import structlog
structlog.configure(logger_factory=structlog.PrintLoggerFactory(file=sys.stderr))
{prelude}
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # what every huskyloc daemon installs
with base:
    print("driving", flush=True)
    while True:
        base.set_velocity(0.4, 0.0)
        time.sleep(0.05)
"""


@pytest.mark.timeout(60)
def test_sigterm_sends_zero(base_fake: FakeHandle) -> None:
    from conftest import REPO_ROOT, child_env

    prelude = base_fake.child_prelude()
    if prelude is None:
        pytest.skip("this backend's fake cannot be reached from a subprocess")
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(prelude=textwrap.dedent(prelude))],
                             cwd=REPO_ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                             text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "driving"
        assert base_fake.wait_for_wire(nonzero, 5.0, since_s=0.0) is not None
        signalled_s = time.monotonic()
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=10) == 0
    finally:
        reap(child)
    after = base_fake.wire_commands(signalled_s)
    assert after and after[-1].is_zero


def test_mcu_estop_is_latched_until_released_and_never_resumes(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base
    base.set_velocity(0.5, 0.0)
    assert fake.wait_for_wire(nonzero, 1.0) is not None
    fake.set_estop(True)
    deadline_s = time.monotonic() + 2.0
    while not base.estop_latched and time.monotonic() < deadline_s:
        time.sleep(0.02)
    assert base.estop_latched and base.status().estop_latched
    latched_s = time.monotonic()
    with pytest.raises(EStopLatchedError):
        base.set_velocity(0.5, 0.0)
    fake.set_estop(False)  # the hardware stop goes away...
    time.sleep(0.4)
    assert base.estop_latched  # ...the latch stays
    assert all(c.is_zero for c in fake.wire_commands(latched_s + base_rig.cycle_s + SLACK_S))
    released_s = time.monotonic()
    base.release_estop()
    time.sleep(0.2)
    assert all(c.is_zero for c in fake.wire_commands(released_s))  # release alone never moves
    base.set_velocity(0.3, 0.0)
    moving = fake.wait_for_wire(nonzero, 1.0, since_s=released_s)
    assert moving is not None
    before = [c for c in fake.wire_commands(released_s) if c.t_s <= moving.t_s]
    assert before[0].is_zero  # zero went out before any motion (spec §6.6)


def test_operator_estop_zeroes_and_latches(base_rig: BaseRig) -> None:
    base = base_rig.base
    fake = base_rig.fake
    if fake is not None:
        base.set_velocity(0.5, 0.0)
        assert fake.wait_for_wire(nonzero, 1.0) is not None
    asked_s = time.monotonic()
    base.request_estop("test")
    with pytest.raises(EStopLatchedError):
        base.set_velocity(0.1, 0.0)
    base.set_velocity(0.0, 0.0)  # zero is always allowed
    if fake is not None:
        stopped = fake.wait_for_wire(zero, 1.0, since_s=asked_s)
        assert stopped is not None and stopped.t_s - asked_s < base_rig.cycle_s + SLACK_S
    base.release_estop()
    assert not base.estop_latched


def test_odometry_follows_the_wheels(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base
    drive(base_rig, 0.5, 0.0, 0.6)
    base.stop()
    time.sleep(0.3)
    odom = base.odometry()
    left_m, right_m = fake.wheel_travel_m()
    assert odom.x_m > 0.15 and abs(odom.y_m) < 0.02 and abs(odom.yaw_rad) < 0.05
    assert odom.x_m == pytest.approx((left_m + right_m) / 2, rel=0.2, abs=0.05)  # A300 integrates speeds
    drive(base_rig, 0.0, 1.0, 0.5)
    base.stop()
    time.sleep(0.3)
    assert base.odometry().yaw_rad > 0.15  # counter-clockwise turn, positive yaw


def test_unplug_reads_stale_and_replug_recovers(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base
    base.set_velocity(0.3, 0.0)
    fake.unplug()
    deadline_s = time.monotonic() + 2.0
    while base.status().connected and time.monotonic() < deadline_s:
        time.sleep(0.02)
    assert not base.status().connected
    frozen = base.odometry()
    time.sleep(0.6)
    assert base.odometry().t_mono_s == frozen.t_mono_s  # old time: reads as stale, not fresh
    assert base.odometry_fresh(0.5) is None
    fake.replug()
    deadline_s = time.monotonic() + 5.0
    while not (base.status().connected and base.odometry_fresh(0.3)) and time.monotonic() < deadline_s:
        time.sleep(0.05)
    assert base.status().connected and base.odometry_fresh(0.3) is not None
    back_s = time.monotonic()
    base.set_velocity(0.2, 0.0)
    assert fake.wait_for_wire(nonzero, 1.0, since_s=back_s) is not None


def test_silent_device_reads_disconnected_then_recovers(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base
    fake.set_silent(True)
    deadline_s = time.monotonic() + 3.0
    while base.status().connected and time.monotonic() < deadline_s:
        time.sleep(0.02)
    assert not base.status().connected and base.odometry_fresh(0.3) is None
    fake.set_silent(False)
    deadline_s = time.monotonic() + 5.0
    while not (base.status().connected and base.odometry_fresh(0.3)) and time.monotonic() < deadline_s:
        time.sleep(0.05)
    assert base.status().connected and base.odometry_fresh(0.3) is not None
