"""systemd integration without libsystemd: the ``sd_notify`` datagram protocol.

systemd passes ``NOTIFY_SOCKET`` (a filesystem path, or ``@name`` for the abstract namespace)
to ``Type=notify`` services, and ``WATCHDOG_USEC`` / ``WATCHDOG_PID`` when ``WatchdogSec=`` is
set. Messages are newline-separated ``KEY=value`` assignments in one datagram: ``READY=1``,
``STATUS=...``, ``WATCHDOG=1``, ``STOPPING=1``. Outside systemd (no ``NOTIFY_SOCKET``) every
call is a no-op, so the daemon runs the same from a terminal.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

import structlog

from drivers.clock import SYSTEM_CLOCK, Clock

__all__ = ["Notifier"]

log = structlog.get_logger(__name__)


class Notifier:
    """``sd_notify`` over ``NOTIFY_SOCKET``. :meth:`watchdog` may be called every control tick:
    it sends ``WATCHDOG=1`` at most every quarter of ``WatchdogSec`` (real time, ``clock``)."""

    def __init__(self, socket_path: str | None, *, watchdog_interval_s: float | None = None,
                 clock: Clock = SYSTEM_CLOCK):
        self.socket_path = socket_path or None
        self.watchdog_interval_s = watchdog_interval_s
        self.clock = clock
        self._sock: socket.socket | None = None
        self._address_bytes = b""
        self._last_ping_s = float("-inf")
        self.sent = 0
        self.failures = 0
        if self.socket_path is not None:
            self._address_bytes = self._address(self.socket_path)
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None, *,
                         clock: Clock = SYSTEM_CLOCK) -> Notifier:
        """From ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` (sd_watchdog_enabled)."""
        env = os.environ if environ is None else environ
        interval_s: float | None = None
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or (pid.isdigit() and int(pid) == os.getpid())):
            interval_s = int(usec) / 1e6
        return cls(env.get("NOTIFY_SOCKET"), watchdog_interval_s=interval_s, clock=clock)

    @staticmethod
    def _address(path: str) -> bytes:
        if path.startswith("@"):
            return b"\0" + path[1:].encode()  # abstract namespace
        if not path.startswith("/"):
            raise ValueError(f"NOTIFY_SOCKET must be an absolute path or @name, got {path!r}")
        return path.encode()

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, **fields: str | int) -> bool:
        """Send ``KEY=value`` lines (``notify(READY=1, STATUS="...")``); False if not sent."""
        if self._sock is None:
            return False
        message = "\n".join(f"{key}={_one_line(str(value))}" for key, value in fields.items())
        try:
            self._sock.sendto(message.encode(), self._address_bytes)
        except OSError as exc:
            self.failures += 1
            if self.failures == 1 or self.failures % 100 == 0:
                log.warning("systemd.notify_failed", error=str(exc), count=self.failures)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        return self.notify(READY=1, **({"STATUS": status} if status else {}))

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def stopping(self, status: str | None = None) -> bool:
        return self.notify(STOPPING=1, **({"STATUS": status} if status else {}))

    def watchdog(self) -> bool:
        """Ping the watchdog if enabled and a quarter interval has passed since the last ping."""
        if self._sock is None or self.watchdog_interval_s is None:
            return False
        now_s = self.clock.monotonic()
        if now_s - self._last_ping_s < self.watchdog_interval_s / 4.0:
            return False
        self._last_ping_s = now_s
        return self.notify(WATCHDOG=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _one_line(text: str) -> str:
    # a newline would start a new assignment in the datagram
    return text.replace("\n", " ")
