"""The simulator's clock (a :class:`drivers.clock.Clock`).

``realtime_factor`` N > 0: sim time runs N times as fast as the wall clock (``sleep(d)`` waits
``d / N`` real seconds); the world steps its physics to catch up with the clock.

``realtime_factor`` 0, *as fast as possible*: sim time moves only when a thread sleeps on the
clock, and ``sleep(d)`` returns as soon as the physics has been stepped ``d`` ahead, without
waiting. Several threads may sleep at once: time is always advanced to the *earliest* pending
wake-up first, so each thread wakes at its own deadline and time advances at the pace of the
fastest loop, not the sum of them. A thread that has just woken holds time still until it
sleeps again, for at most ``busy_grace_s`` of real time (so a thread that blocks elsewhere or
exits cannot freeze the simulation); computation inside that grace takes no sim time.

The world registers an *advance hook* that steps the physics; it runs in the sleeping thread
for every tick (``tick_s``, the physics step), so events such as beacon fixes are delivered in
sim-time order and a run with a given seed is reproducible.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable

from drivers.clock import SYSTEM_CLOCK, Clock

__all__ = ["SimClock"]

AdvanceHook = Callable[[float], None]
_EPS_S = 1e-9


class SimClock:
    """Sim time in seconds, starting at ``start_s``."""

    def __init__(self, realtime_factor: float = 1.0, *, tick_s: float = 0.01, start_s: float = 0.0,
                 wall: Clock = SYSTEM_CLOCK, busy_grace_s: float = 0.05):
        if realtime_factor < 0:
            raise ValueError(f"realtime_factor must be >= 0, got {realtime_factor}")
        if tick_s <= 0:
            raise ValueError(f"tick_s must be > 0, got {tick_s}")
        self.realtime_factor = float(realtime_factor)
        self.tick_s = float(tick_s)
        self._wall = wall
        self._start_s = float(start_s)
        self._wall0_s = wall.monotonic()
        self._now_s = float(start_s)
        self._cond = threading.Condition()
        self._waiting: list[tuple[float, int]] = []
        self._tokens = itertools.count()
        self._advancing = False
        self._hooks: list[AdvanceHook] = []
        self.busy_grace_s = busy_grace_s
        # threads on their way into sleep(): the advancing thread steps aside for them, since
        # a plain lock would let it re-acquire before they ever get in
        self._entry_lock = threading.Lock()
        self._entering = 0
        self._busy: dict[int, float] = {}  # thread id -> wall time it woke from sleep

    @property
    def stepped(self) -> bool:
        """True when time only moves on :meth:`sleep` (``realtime_factor`` 0)."""
        return self.realtime_factor == 0

    def add_advance_hook(self, hook: AdvanceHook) -> None:
        """``hook(t_s)`` is called whenever stepped time reaches ``t_s`` (one tick at a time)."""
        self._hooks.append(hook)

    def monotonic(self) -> float:
        if self.stepped:
            return self._now_s
        return self._start_s + self.realtime_factor * (self._wall.monotonic() - self._wall0_s)

    def sleep(self, duration_s: float) -> None:
        if duration_s <= 0:
            return
        if not self.stepped:
            self._wall.sleep(duration_s / self.realtime_factor)
            return
        me = threading.get_ident()
        with self._entry_lock:
            self._entering += 1
        with self._cond:
            with self._entry_lock:
                self._entering -= 1
            self._busy.pop(me, None)
            target_s = self._now_s + duration_s
            token = (target_s, next(self._tokens))
            heapq.heappush(self._waiting, token)
            try:
                while self._now_s < target_s - _EPS_S:
                    if self._advancing or self._waiting[0] != token:
                        self._cond.wait(0.05)
                        continue
                    self._advance_locked(target_s)
            finally:
                self._waiting.remove(token)
                heapq.heapify(self._waiting)
                self._busy[me] = self._wall.monotonic()
                self._cond.notify_all()

    def advance(self, duration_s: float) -> None:
        """Step time ahead by ``duration_s`` (stepped mode only): ``sleep`` by another name,
        for tests and tools that drive the simulation from outside."""
        if not self.stepped:
            raise RuntimeError("advance() needs realtime_factor 0")
        self.sleep(duration_s)

    def _advance_locked(self, target_s: float) -> None:
        """Advance to ``target_s`` tick by tick, stopping early at any earlier waiter's deadline
        that appears meanwhile. Called with the lock held; runs the hooks without it."""
        self._advancing = True
        try:
            # give runnable threads (which may be about to sleep with an earlier deadline) the
            # interpreter once per advance; without it one loop can run alone for a whole GIL slice
            self._cond.release()
            try:
                time.sleep(0)
            finally:
                self._cond.acquire()
            while self._now_s < target_s - _EPS_S:
                self._wait_for_busy_threads()
                limit_s = min(target_s, self._waiting[0][0]) if self._waiting else target_s
                if limit_s <= self._now_s + _EPS_S:
                    break
                next_tick_s = (int(self._now_s / self.tick_s + _EPS_S) + 1) * self.tick_s
                step_to_s = min(limit_s, next_tick_s)
                self._now_s = step_to_s
                self._cond.release()
                try:
                    for hook in self._hooks:
                        hook(step_to_s)
                finally:
                    self._cond.acquire()
                self._cond.notify_all()
        finally:
            self._advancing = False
            self._cond.notify_all()

    def _wait_for_busy_threads(self) -> None:
        """Let threads that just woke go back to sleep before time moves on (lock held)."""
        while True:
            now_s = self._wall.monotonic()
            for ident, woke_s in list(self._busy.items()):
                if now_s - woke_s >= self.busy_grace_s:
                    del self._busy[ident]  # busy for too long, blocked elsewhere, or gone
            if not self._busy and not self._entering:
                return
            self._cond.wait(min(0.002, self.busy_grace_s / 5))
