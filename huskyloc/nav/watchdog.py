"""Loop supervision: the in-process stall detector and the systemd listener.

Two layers watch the control loop. :class:`LoopWatchdog` (a thread, real time) latches an
e-stop on the base when the loop has not ticked for ``nav.watchdog_s``, so a loop that hangs
and later wakes up cannot drive on as if nothing happened (DESIGN.md §8.3); meanwhile the
base's own command timeout has already zeroed the wheels. :class:`SystemdListener` pings the
systemd watchdog from the loop (so a hung loop stops the pings and systemd restarts the
service) and keeps ``STATUS=`` current. :class:`BaseLinkWait` keeps both quiet, and the base
stopped, while the navigator waits out a lost base link (:mod:`huskyloc.reconnect`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.contracts import Base
from huskyloc.errors import SafetyStopError
from huskyloc.nav.algorithm import StopRequested
from huskyloc.nav.types import NavListener, PoseEstimate, TickSample, Waypoint
from huskyloc.reconnect import LinkMonitor
from huskyloc.systemd import Notifier

__all__ = ["BaseLinkWait", "LoopWatchdog", "SystemdListener"]

log = structlog.get_logger(__name__)


class LoopWatchdog(NavListener):
    """Latch an e-stop when no tick came for ``timeout_s`` (of ``clock``, real time by default)."""

    def __init__(self, base: Base, timeout_s: float, *, clock: Clock = SYSTEM_CLOCK):
        self.base = base
        self.timeout_s = timeout_s
        self.clock = clock
        self.tripped = False
        self._last_s = clock.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="nav-watchdog", daemon=True)

    def start(self) -> LoopWatchdog:
        self._last_s = self.clock.monotonic()
        self._thread.start()
        return self

    def heartbeat(self) -> None:
        self._last_s = self.clock.monotonic()

    def on_tick(self, sample: TickSample) -> None:
        self.heartbeat()

    def on_estimate(self, visit: int, estimate: PoseEstimate, distance_m: float) -> None:
        self.heartbeat()

    def _run(self) -> None:
        while not self._stop.wait(min(0.1, self.timeout_s / 4.0)):
            silent_s = self.clock.monotonic() - self._last_s
            if silent_s > self.timeout_s and not self.tripped:
                # the e-stop first: a log call takes locks (the live view's queue) that a stalled
                # loop may be holding, and ``tripped`` promises the e-stop is latched
                self.base.request_estop("navigation loop stalled")
                self.tripped = True
                log.error("nav.loop_stalled", silent_s=round(silent_s, 2), timeout_s=self.timeout_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


class SystemdListener(NavListener):
    """``WATCHDOG=1`` from every tick (rate-limited by the notifier) and ``STATUS=`` lines."""

    def __init__(self, notifier: Notifier, visits: int | None):
        self.notifier = notifier
        self.visits = visits

    def on_tick(self, sample: TickSample) -> None:
        self.notifier.watchdog()

    def on_waypoint(self, visit: int, waypoint: Waypoint, event: str, t_mono_s: float) -> None:
        total = "∞" if self.visits is None else str(self.visits)
        label = f" ({waypoint.name})" if waypoint.name else ""
        self.notifier.status(f"waypoint {visit + 1}/{total}{label} {event}")

    def on_estimate(self, visit: int, estimate: PoseEstimate, distance_m: float) -> None:
        self.notifier.watchdog()
        total = "∞" if self.visits is None else str(self.visits)
        self.notifier.status(f"waypoint {visit + 1}/{total}, distance {distance_m:.2f} m "
                             f"({estimate.source})")


class BaseLinkWait:
    """The navigator's ``on_link_lost``: with the base stopped, wait (``clock`` time) until
    ``monitor`` sees the base connected again with fresh odometry and the same identity, or
    raise: :class:`SafetyStopError` after the grace, on another device or on an e-stop;
    :class:`StopRequested` on SIGTERM. Meanwhile both watchdogs are fed: the loop is waiting
    on purpose, not hung (and systemd's ``WatchdogSec=`` is no longer than the grace)."""

    def __init__(self, base: Base, monitor: LinkMonitor, *, clock: Clock, max_odometry_age_s: float,
                 watchdog: LoopWatchdog | None = None, notifier: Notifier | None = None,
                 stop_requested: Callable[[], bool] = lambda: False, period_s: float = 0.05):
        self.base = base
        self.monitor = monitor
        self.clock = clock
        self.max_odometry_age_s = max_odometry_age_s
        self.watchdog = watchdog
        self.notifier = notifier
        self.stop_requested = stop_requested
        self.period_s = period_s

    def remember(self) -> None:
        """Take the base's identity while it is known good (before the route starts)."""
        self.monitor.observe(True, self.base.info())

    def __call__(self) -> None:
        if self.notifier is not None:
            self.notifier.status(f"base link lost: stopped, waiting up to {self.monitor.grace_s:g} s for it")
        while True:
            self.base.stop()  # zero on the wire the moment the link is back
            status = self.base.status()
            if self.base.estop_latched or status.estop:
                raise SafetyStopError(f"e-stop while the base link was lost ({self.base.estop_reason or 'reported'})")
            up = status.connected and self.base.odometry_fresh(self.max_odometry_age_s) is not None
            if self.monitor.observe(up, self.base.info(), reason=", ".join(status.faults)):
                return
            if self.stop_requested():
                raise StopRequested()
            if self.watchdog is not None:
                self.watchdog.heartbeat()
            if self.notifier is not None:
                self.notifier.watchdog()
            self.clock.sleep(self.period_s)
