"""The Base contract (DESIGN.md §3, §8), one suite for every backend (see conftest.py).

No assertion rests on a real-time margin (the machine is shared and may be loaded; a pty
ignores the baud rate): things that must happen are waited for with generous deadlines, the
command timeout runs on the driver's :class:`~helpers.WarpClock`, slowed down so that "held
until the timeout" is seen however slow the machine is and then jumped past it, and "within
one cycle" is counted in commands on the wire, not in seconds.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import pytest

from drivers.errors import EStopLatchedError
from helpers import reap, renew_until, wait_until

if TYPE_CHECKING:
    from conftest import BaseRig, FakeHandle, WireCommand

pytestmark = pytest.mark.timeout(30)

#: the driver's clock runs this much slower than real time where a test must see a command held
SLOW_RATE = 0.01
#: commands on the wire that may still carry the old value after a change the driver has made:
#: the one the pump had already taken, and one still being read by the fake
IN_FLIGHT = 2


def nonzero(command: WireCommand) -> bool:
    return not command.is_zero


def zero(command: WireCommand) -> bool:
    return command.is_zero


def drive_until(rig: BaseRig, linear_mps: float, angular_radps: float, done: Callable[[], bool],
                timeout_s: float = 15.0) -> bool:
    """Keep renewing a command (as a caller's control loop does) until ``done()``, then stop."""
    try:
        return renew_until(lambda: rig.base.set_velocity(linear_mps, angular_radps), done, timeout_s, 0.05)
    finally:
        rig.base.stop()


def settled_after(commands: list[WireCommand], predicate: Callable[[WireCommand], bool]) -> bool:
    """True when, from the first command matching ``predicate`` on, every command matches."""
    first = next((i for i, c in enumerate(commands) if predicate(c)), None)
    return first is not None and all(predicate(c) for c in commands[first:])


def test_answers_with_status_info_and_fresh_odometry(base_rig: BaseRig) -> None:
    status = base_rig.base.status()
    assert status.connected and not status.estop_latched
    assert base_rig.base.info()["backend"]
    assert wait_until(lambda: base_rig.base.odometry_fresh(0.5) is not None, 10.0)
    base_rig.base.stop()  # always allowed, drives nothing


def test_command_reaches_the_wire_with_the_right_signs(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base_rig.base.set_velocity(0.5, 0.0)
    forward = fake.wait_for_wire(nonzero, 10.0)
    assert forward is not None and forward.left_mps == pytest.approx(0.5, abs=0.011)
    assert forward.right_mps == pytest.approx(0.5, abs=0.011)
    base_rig.base.set_velocity(0.0, 1.0)
    turn = fake.wait_for_wire(lambda c: c.right_mps != c.left_mps, 10.0)
    assert turn is not None and turn.right_mps > 0 > turn.left_mps  # counter-clockwise


def test_limits_are_applied(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base_rig.base.set_velocity(5.0, 3.0)
    command = fake.wait_for_wire(nonzero, 10.0)
    assert command is not None
    assert max(abs(command.left_mps), abs(command.right_mps)) <= fake.max_wheel_mps + 1e-9
    assert command.right_mps > command.left_mps  # still a left turn, only slower


def test_command_is_resent_every_cycle_at_10hz_or_more_even_when_idle(base_rig: BaseRig) -> None:
    """The rate is the pump's period (>= 10 Hz); what a test can check on a loaded machine is
    that every cycle puts a command on the wire, and that idle commands are zeros (spec §6.6)."""
    fake = base_rig.require_fake()
    pump = base_rig.base.command_pump
    assert pump is not None  # both hardware backends re-send through one
    assert pump.period_s <= 0.1
    start_s = time.monotonic()
    cycles_0 = pump.cycles
    assert wait_until(lambda: pump.cycles >= cycles_0 + 10, 20.0)
    cycles = pump.cycles - cycles_0
    # every cycle's command arrives (the last one may still be in flight)
    assert wait_until(lambda: len(fake.wire_commands(start_s)) >= cycles - 1, 10.0)
    idle = fake.wire_commands(start_s)
    assert all(c.is_zero for c in idle) and pump.write_errors == 0
    assert all(b.t_s >= a.t_s for a, b in itertools.pairwise(idle))


def test_silent_caller_is_held_until_the_timeout_then_zeroed_within_a_cycle(base_rig: BaseRig) -> None:
    fake, base, clock = base_rig.require_fake(), base_rig.base, base_rig.clock
    clock.set_rate(SLOW_RATE)  # the 0.25 s timeout now lasts 25 s of real time
    sent_s = time.monotonic()
    base.set_velocity(0.4, 0.0)
    commanded_s = clock.monotonic()
    first = fake.wait_for_wire(nonzero, 10.0, since_s=sent_s)
    assert first is not None
    # held: re-sent every cycle, never zeroed, while the timeout has not passed
    assert wait_until(lambda: len(fake.wire_commands(first.t_s)) >= 4, 10.0)
    held = fake.wire_commands(first.t_s)
    assert clock.monotonic() - commanded_s < base_rig.cmd_timeout_s  # (the test was not too slow)
    assert all(nonzero(c) for c in held)
    passed_s = time.monotonic()
    clock.advance(base_rig.cmd_timeout_s)  # the caller has now been silent for longer
    assert base.current_command().is_zero
    # zero on the wire from the next cycle on, and only zeros after it
    stopped = fake.wait_for_wire(zero, 10.0, since_s=first.t_s)
    assert stopped is not None and stopped.t_s >= passed_s
    assert wait_until(lambda: len(fake.wire_commands(stopped.t_s)) >= 4, 10.0)
    after = fake.wire_commands(passed_s)
    assert settled_after(after, zero) and sum(map(nonzero, after)) <= IN_FLIGHT


def test_close_sends_zero(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base_rig.base.set_velocity(0.5, 0.0)
    assert fake.wait_for_wire(nonzero, 10.0) is not None
    closing_s = time.monotonic()
    base_rig.base.close()
    # the zero may still be on its way (a loaded machine); a base that sent none never gets there
    assert wait_until(lambda: (after := fake.wire_commands(closing_s)) and after[-1].is_zero, 10.0)
    base_rig.base.close()  # idempotent


def test_exception_in_the_with_block_sends_zero(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    with pytest.raises(RuntimeError, match="planner crashed"), base_rig.base as base:
        base.set_velocity(0.5, 0.0)
        assert fake.wait_for_wire(nonzero, 10.0) is not None
        raise RuntimeError("planner crashed")
    assert wait_until(lambda: fake.wire_commands()[-1].is_zero, 10.0)  # (the zero may be in flight)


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
    # the child is gone, but the fake may still be reading its last bytes
    assert wait_until(lambda: (after := base_fake.wire_commands(signalled_s)) and after[-1].is_zero, 10.0)


def test_mcu_estop_is_latched_until_released_and_never_resumes(base_rig: BaseRig) -> None:
    fake, base = base_rig.require_fake(), base_rig.base
    base_rig.clock.set_rate(SLOW_RATE)  # the command cannot time out: only the e-stop zeroes it
    base.set_velocity(0.5, 0.0)
    assert fake.wait_for_wire(nonzero, 10.0) is not None
    pressed_s = time.monotonic()
    fake.set_estop(True)
    assert wait_until(lambda: base.estop_latched, 10.0)
    assert base.status().estop_latched and base.current_command().is_zero
    with pytest.raises(EStopLatchedError):
        base.set_velocity(0.5, 0.0)
    assert fake.wait_for_wire(zero, 10.0, since_s=pressed_s) is not None
    fake.set_estop(False)  # the hardware stop goes away...
    time.sleep(0.4)
    assert base.estop_latched  # ...the latch stays
    assert settled_after(fake.wire_commands(pressed_s), zero)  # zero once latched, and it stays zero
    released_s = time.monotonic()
    base.release_estop()
    # release alone never moves: zeros keep flowing
    assert wait_until(lambda: len(fake.wire_commands(released_s)) >= 3, 10.0)
    assert all(c.is_zero for c in fake.wire_commands(released_s))
    base.set_velocity(0.3, 0.0)
    moving = fake.wait_for_wire(nonzero, 10.0, since_s=released_s)
    assert moving is not None
    before = [c for c in fake.wire_commands(released_s) if c.t_s <= moving.t_s]
    assert before[0].is_zero  # zero went out before any motion (spec §6.6)


def test_operator_estop_zeroes_and_latches(base_rig: BaseRig) -> None:
    base = base_rig.base
    fake = base_rig.fake
    base_rig.clock.set_rate(SLOW_RATE)  # the command cannot time out: only the e-stop zeroes it
    if fake is not None:
        base.set_velocity(0.5, 0.0)
        assert fake.wait_for_wire(nonzero, 10.0) is not None
    asked_s = time.monotonic()
    base.request_estop("test")
    assert base.current_command().is_zero  # at once, for the next cycle to send
    with pytest.raises(EStopLatchedError):
        base.set_velocity(0.1, 0.0)
    base.set_velocity(0.0, 0.0)  # zero is always allowed
    if fake is not None:
        stopped = fake.wait_for_wire(zero, 10.0, since_s=asked_s)
        assert stopped is not None
        assert wait_until(lambda: len(fake.wire_commands(stopped.t_s)) >= 3, 10.0)
        after = fake.wire_commands(asked_s)
        assert settled_after(after, zero) and sum(map(nonzero, after)) <= IN_FLIGHT  # within a cycle
    base.release_estop()
    assert not base.estop_latched


def test_odometry_follows_the_wheels(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base

    def travel_m() -> float:
        left_m, right_m = fake.wheel_travel_m()
        return (left_m + right_m) / 2

    assert drive_until(base_rig, 0.5, 0.0, lambda: travel_m() > 0.25)

    def caught_up() -> bool:  # wheels stopped and the last encoder report in
        return base.odometry().x_m == pytest.approx(travel_m(), rel=0.2, abs=0.05)  # A300 integrates speeds

    assert wait_until(caught_up, 10.0)
    odom = base.odometry()
    assert odom.x_m > 0.15 and abs(odom.y_m) < 0.02 and abs(odom.yaw_rad) < 0.05
    # counter-clockwise turn, positive yaw (a clockwise one never gets there)
    assert drive_until(base_rig, 0.0, 1.0, lambda: base.odometry().yaw_rad > 0.3)


def test_unplug_reads_stale_and_replug_recovers(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base
    base.set_velocity(0.3, 0.0)
    fake.unplug()
    assert wait_until(lambda: not base.status().connected, 10.0)
    frozen = base.odometry()
    time.sleep(0.6)
    assert base.odometry().t_mono_s == frozen.t_mono_s  # old time: reads as stale, not fresh
    assert base.odometry_fresh(0.5) is None
    fake.replug()
    assert wait_until(lambda: base.status().connected and base.odometry_fresh(0.3) is not None, 15.0)
    back_s = time.monotonic()
    base.set_velocity(0.2, 0.0)
    assert fake.wait_for_wire(nonzero, 10.0, since_s=back_s) is not None


def test_silent_device_reads_disconnected_then_recovers(base_rig: BaseRig) -> None:
    fake = base_rig.require_fake()
    base = base_rig.base
    fake.set_silent(True)
    # both, eventually: "disconnected" comes as soon as one A300 wheel is silent for its
    # feedback timeout, while a frame another node sent just before going quiet may still be
    # in the bus queue and refresh the odometry (seen once under load)
    assert wait_until(lambda: not base.status().connected and base.odometry_fresh(0.3) is None, 10.0)
    fake.set_silent(False)
    assert wait_until(lambda: base.status().connected and base.odometry_fresh(0.3) is not None, 15.0)
