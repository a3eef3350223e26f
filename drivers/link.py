"""One reconnecting reader for every device link, and the one back-off policy it uses.

In the spirit of pyserial's ``serial.threaded.ReaderThread``: a :class:`ReconnectingReader`
thread owns a link's handle (a serial port, a CAN bus, a video capture, a start-up-checked
Horizon link) and runs::

    open ─► connection_made ─► read, read, read … ─┬─► close ─► connection_lost ─► back off ─► open …
      │                                            │
      └─ fails: open_failed, back off, open again  └─ read raised (LinkLostError, or anything else)

The device facade supplies what differs as callables (``open``, ``read``, ``close`` and the
three notifications); the loop, the counting and the waits exist once, here.

Back-off (:class:`Backoff`, checked in one place, its constructor): after the link is lost and
after every failed open the reader waits ``initial_s × factor^(n-1)``, at most ``max_s``, where
``n`` counts the failures since the link was last up (the loss itself is the first). With
``retry_at_once`` the first reopen after a loss is tried without waiting (a link whose loss was
detected late, by silence, has waited already). ``factor=1`` is a constant period. Waits are
real time (``threading.Event.wait``): a device comes back on the wall clock, whatever clock
stamps its data, and :meth:`ReconnectingReader.stop` ends any wait at once.
"""

from __future__ import annotations

import math
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import structlog

from drivers.errors import TransportError

__all__ = ["Backoff", "LinkLostError", "ReconnectingReader"]

log = structlog.get_logger(__name__)

H = TypeVar("H")

#: an exponent beyond this changes nothing (the cap is reached long before) but could overflow
_MAX_EXPONENT = 64


@dataclass(frozen=True, slots=True)
class Backoff:
    """Waits between reconnect attempts: ``initial_s``, times ``factor`` per failure, at most
    ``max_s``. Raises ValueError (naming the field) for a policy that cannot work."""

    initial_s: float = 0.5
    max_s: float = 5.0
    factor: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.initial_s) and self.initial_s > 0):
            raise ValueError(f"initial_s: must be > 0, got {self.initial_s}")
        if not (math.isfinite(self.max_s) and self.max_s >= self.initial_s):
            raise ValueError(f"max_s: must be >= initial_s ({self.initial_s}), got {self.max_s}")
        if not (math.isfinite(self.factor) and self.factor >= 1.0):
            raise ValueError(f"factor: must be >= 1, got {self.factor}")

    @classmethod
    def from_fields(cls, initial_s: float, max_s: float, factor: float = 2.0, *,
                    initial_name: str = "reconnect_backoff_s", max_name: str = "reconnect_backoff_max_s") -> Backoff:
        """Built from two settings fields; the ValueError names those fields, so a config
        loader can name the key (``reconnect_backoff_max_s: must be >= reconnect_backoff_s ...``)."""
        try:
            return cls(initial_s, max_s, factor)
        except ValueError as exc:
            names = {"initial_s": initial_name, "max_s": max_name}
            raise ValueError(re.sub(r"\b(initial_s|max_s)\b", lambda m: names[m.group(1)], str(exc))) from None

    @classmethod
    def constant(cls, period_s: float) -> Backoff:
        """The same wait every time."""
        return cls(period_s, period_s, 1.0)

    def delay_s(self, failures: int) -> float:
        """The wait after the ``failures``-th failure in a row (1-based)."""
        exponent = min(max(failures, 1) - 1, _MAX_EXPONENT)
        return min(self.initial_s * self.factor ** exponent, self.max_s)


class LinkLostError(TransportError):
    """Raised by a ``read`` callable: the link is gone (grab failed, device silent, ...)."""


def _ignore(*_: object) -> None:
    pass


class ReconnectingReader(Generic[H]):
    """A daemon thread that keeps one link open and reads it (see the module docstring).

    :param open: returns a new handle, or raises (any ``Exception``) when the device is not there.
    :param read: one read of ``handle`` and the dispatch of what came; raises to drop the link.
        It must return within a bounded time (a read timeout), so :meth:`stop` is prompt.
    :param close: releases a handle (best effort; its exceptions are logged and ignored).
    :param connection_made: called on the reader thread with each handle it opened (not with
        one given to :meth:`start`, which the owner opened itself).
    :param connection_lost: called with the exception that ended a connection, after ``close``.
    :param open_failed: called with the exception and the number of failed opens in a row.
    :param interrupt: called by :meth:`stop` with the current handle to cut a blocking read short.
    :param pause: how the back-off waits (default: a real-time wait that :meth:`stop` cuts
        short); tests script it to see the waits without timing them.
    """

    def __init__(self, *, open: Callable[[], H], read: Callable[[H], None], close: Callable[[H], None],
                 backoff: Backoff, name: str, retry_at_once: bool = False,
                 connection_made: Callable[[H], None] = _ignore,
                 connection_lost: Callable[[BaseException], None] = _ignore,
                 open_failed: Callable[[BaseException, int], None] = _ignore,
                 interrupt: Callable[[H], None] = _ignore, pause: Callable[[float], object] | None = None):
        self.backoff = backoff
        self.name = name
        self.retry_at_once = retry_at_once
        self._open, self._read, self._close = open, read, close
        self._made, self._lost, self._open_failed, self._interrupt = (
            connection_made, connection_lost, open_failed, interrupt)
        self._stop = threading.Event()
        self._pause: Callable[[float], object] = pause or self._stop.wait
        self._handle: H | None = None
        self._thread: threading.Thread | None = None

    @property
    def handle(self) -> H | None:
        """The open handle, or None while disconnected."""
        return self._handle

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s`` (real time); True as soon as :meth:`stop` was called."""
        return self._stop.wait(timeout_s)

    def start(self, handle: H | None = None) -> None:
        """Start the thread, serving ``handle`` first if the owner opened one already."""
        if self._thread is not None or self._stop.is_set():
            return
        self._handle = handle
        self._thread = threading.Thread(target=self._run, args=(handle,), name=self.name, daemon=True)
        self._thread.start()

    def stop(self, join_timeout_s: float = 2.0) -> bool:
        """Stop the thread (it closes the handle it holds); False if it did not end in time."""
        self._stop.set()
        handle = self._handle
        if handle is not None:
            try:
                self._interrupt(handle)
            except Exception as exc:  # best effort: the read timeout ends the read anyway
                log.debug("link.interrupt_failed", link=self.name, error=str(exc))
        thread = self._thread
        if thread is None or thread is threading.current_thread():
            return True
        thread.join(timeout=join_timeout_s)
        return not thread.is_alive()

    # -- the thread ----------------------------------------------------------------------------
    def _run(self, handle: H | None) -> None:
        failures = 0
        while not self._stop.is_set():
            if handle is None:
                handle = self._try_open(failures)
                if handle is None:
                    failures += 1
                    self._pause(self.backoff.delay_s(failures))
                    continue
            failures = 0
            error = self._serve(handle)
            handle = None
            if error is None:  # stopped
                return
            failures = 1
            self._lost(error)
            if not self.retry_at_once:
                self._pause(self.backoff.delay_s(failures))

    def _try_open(self, failures: int) -> H | None:
        try:
            handle = self._open()
        except Exception as exc:  # whatever the device does, the thread carries on
            self._open_failed(exc, failures + 1)
            return None
        self._handle = handle
        if self._stop.is_set():  # stop() raced the open: it could not interrupt this handle
            return handle
        try:
            self._made(handle)
        except Exception:
            log.exception("link.connection_made_failed", link=self.name)
        return handle

    def _serve(self, handle: H) -> BaseException | None:
        """Read until stopped (None) or the link fails (its exception); closes ``handle``."""
        self._handle = handle
        error: BaseException | None = None
        try:
            while not self._stop.is_set():
                self._read(handle)
        except Exception as exc:  # the thread must survive anything the device does
            error = exc if not self._stop.is_set() else None
        finally:
            self._handle = None
            try:
                self._close(handle)
            except Exception as exc:  # a vanished device may fail to close; it is gone anyway
                log.debug("link.close_failed", link=self.name, error=str(exc))
        return error
