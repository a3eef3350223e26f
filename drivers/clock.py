"""Injectable clocks. Daemons and drivers never read the wall clock directly: they take a
:class:`Clock`, so the simulator can run faster than real time and tests can script time."""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

__all__ = ["SYSTEM_CLOCK", "Clock", "SystemClock"]


@runtime_checkable
class Clock(Protocol):
    """A monotonic clock and a sleep that advances it."""

    def monotonic(self) -> float:
        """Seconds on a monotonic time base (``time.monotonic()`` for the real world)."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Block until ``duration_s`` of this clock's time has passed."""
        ...


class SystemClock:
    """The process's real monotonic clock."""

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)


SYSTEM_CLOCK = SystemClock()
