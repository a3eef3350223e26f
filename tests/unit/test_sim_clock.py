"""SimClock: stepped (realtime_factor 0) and scaled real time."""

from __future__ import annotations

import threading
import time

import pytest

from drivers.clock import Clock
from drivers.sim.clock import SimClock
from helpers import ScriptedClock


def test_is_a_clock() -> None:
    assert isinstance(SimClock(0), Clock)


def test_realtime_factor_scales_the_wall_clock() -> None:
    wall = ScriptedClock(step_s=None)  # a wall clock the test moves by hand
    clock = SimClock(4.0, wall=wall)
    assert clock.monotonic() == 0.0
    wall.now_s += 0.5
    assert clock.monotonic() == pytest.approx(2.0)
    clock.sleep(1.0)  # one sim second is a quarter of a real one
    assert wall.slept_s == [pytest.approx(0.25)]
    assert clock.monotonic() == pytest.approx(3.0)


def test_stepped_sleep_advances_without_waiting() -> None:
    ticks: list[float] = []
    clock = SimClock(0, tick_s=0.01)
    clock.add_advance_hook(ticks.append)
    real0 = time.monotonic()
    for _ in range(100):
        clock.sleep(0.1)
    assert time.monotonic() - real0 < 5.0  # ten sim seconds, no real waiting
    assert clock.monotonic() == pytest.approx(10.0)
    assert len(ticks) == 1000 and ticks == sorted(ticks)
    assert ticks[0] == pytest.approx(0.01)


def test_stepped_time_stands_still_without_sleepers() -> None:
    clock = SimClock(0)
    t0 = clock.monotonic()
    time.sleep(0.02)
    assert clock.monotonic() == t0


@pytest.mark.timeout(30)
def test_two_sleepers_wake_at_their_own_deadlines() -> None:
    clock = SimClock(0, tick_s=0.01)
    wakes: dict[str, list[float]] = {"fast": [], "slow": []}
    start = threading.Barrier(2)

    def loop(name: str, period_s: float, count: int) -> None:
        start.wait()
        for _ in range(count):
            clock.sleep(period_s)
            wakes[name].append(clock.monotonic())

    threads = [threading.Thread(target=loop, args=("fast", 0.05, 40)),
               threading.Thread(target=loop, args=("slow", 0.125, 16))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=20)
    assert not any(t.is_alive() for t in threads)
    # time advanced at the pace of the loops (about 2 s), not the sum of their sleeps (4 s)
    # (a loaded host may let a woken thread overrun the busy grace now and then: some slack)
    assert 2.0 - 1e-6 <= clock.monotonic() < 3.2
    for name, period in (("fast", 0.05), ("slow", 0.125)):
        gaps = [b - a for a, b in zip(wakes[name], wakes[name][1:], strict=False)]
        assert min(gaps) >= period - 1e-6  # nobody woke early


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="realtime_factor"):
        SimClock(-1)
    with pytest.raises(RuntimeError):
        SimClock(1.0).advance(1.0)
