"""Clocks a test scripts while the code under test keeps running on its own threads."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

__all__ = ["ScriptedClock", "WarpClock"]


class WarpClock:
    """Real monotonic time that a test may slow down and jump forward (never back).

    A driver given this clock behaves normally until the test calls :meth:`set_rate`: with a
    rate of 0.01 a 0.25 s command timeout lasts 25 s of real time, so "held until the timeout"
    is seen however slow the machine is, and :meth:`advance` then passes the timeout at a
    moment the test chooses. Threads that wait in real time (a pump's cycle) are unaffected.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._anchor_real_s = time.monotonic()
        self._anchor_s = self._anchor_real_s
        self._rate = 1.0

    def monotonic(self) -> float:
        with self._lock:
            return self._anchor_s + (time.monotonic() - self._anchor_real_s) * self._rate

    def sleep(self, duration_s: float) -> None:
        """Until ``duration_s`` of this clock has passed (polling, so a jump ends it early)."""
        end_s = self.monotonic() + duration_s
        while self.monotonic() < end_s:
            time.sleep(0.005)

    def set_rate(self, rate: float) -> None:
        """From now on this clock runs at ``rate`` times real time (> 0)."""
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        with self._lock:
            now_real_s = time.monotonic()
            self._anchor_s += (now_real_s - self._anchor_real_s) * self._rate
            self._anchor_real_s = now_real_s
            self._rate = rate

    def advance(self, duration_s: float) -> None:
        """Jump forward by ``duration_s``."""
        if duration_s < 0:
            raise ValueError(f"a monotonic clock never goes back ({duration_s} s)")
        with self._lock:
            self._anchor_s += duration_s


class ScriptedClock:
    """Time that passes only when the code under test sleeps or the test moves it.

    The one scripted clock of the suites. ``sleep`` records each duration in ``slept_s`` and
    advances in steps of at most ``step_s`` (``None``: the whole sleep in one step), calling
    every hook in ``on_step`` with each step's length, so a simulated plant (a fake base
    integrating its command) keeps pace with the code that sleeps on this clock. A test moves
    time itself with :meth:`advance` / :meth:`advance_to` (stepping the hooks too) or by
    setting ``now_s`` (no hooks: a jump nothing simulated sees).
    """

    def __init__(self, start_s: float = 100.0, step_s: float | None = 0.01) -> None:
        if step_s is not None and not step_s > 0:
            raise ValueError(f"step_s must be > 0 or None, got {step_s}")
        self.now_s = start_s
        self.step_s = step_s
        self.on_step: list[Callable[[float], object]] = []
        self.slept_s: list[float] = []

    def monotonic(self) -> float:
        return self.now_s

    def sleep(self, duration_s: float) -> None:
        """What the code under test calls; a negative duration is recorded and passes no time."""
        self.slept_s.append(duration_s)
        self.advance(max(0.0, duration_s))

    def advance(self, duration_s: float) -> None:
        """Move forward by ``duration_s``, stepping the hooks."""
        if duration_s < 0:
            raise ValueError(f"a monotonic clock never goes back ({duration_s} s)")
        remaining = duration_s
        while remaining > 1e-12:
            dt = remaining if self.step_s is None else min(self.step_s, remaining)
            self.now_s += dt
            remaining -= dt
            for hook in self.on_step:
                hook(dt)

    def advance_to(self, t_s: float) -> None:
        """Move forward to ``t_s`` (nothing if it has passed), the last step landing on it exactly."""
        while self.now_s < t_s - 1e-9:
            dt = t_s - self.now_s if self.step_s is None else min(self.step_s, t_s - self.now_s)
            self.now_s = t_s if dt == t_s - self.now_s else self.now_s + dt
            for hook in self.on_step:
                hook(dt)
