"""Stop signals, once for every daemon (DESIGN.md §8.1: the base is zeroed on SIGTERM and
SIGINT): SIGINT (Ctrl-C), SIGTERM (systemd's stop) and SIGHUP (the terminal went away; its
default action would end the process without the orderly stop).

The first signal calls ``on_stop(name)`` — ask the loop to finish (it zeroes the base within a
cycle), or raise to abandon start-up (the ``with`` blocks then close, and so zero, the devices).
``on_stop`` may be re-pointed as the daemon moves from start-up to its loop. A repeated signal
either raises :class:`KeyboardInterrupt` (``repeat_interrupts=True``: capture, whose drain of
the write queue can take a while on a slow disk, so a second Ctrl-C is the operator's way
out; ``finally`` blocks still zero the base) or calls ``on_stop`` again (nav, whose stop takes
one control tick and whose report is written on the way out: an interrupt would lose it).

The handler runs in the main thread between two bytecodes of whatever it interrupted, so it
takes no lock that code may hold: it records the signal and calls ``on_stop``, and nothing else
(``on_stop`` must keep to that too). It does not log: a log event goes through structlog to the
live view's queue, whose mutex the interrupted code may be holding (it publishes every tick), and
that deadlocked nav on SIGTERM, the watchdog thread blocked behind it and the process hung until
SIGKILL. The signals received are logged (``daemon.signals``) when the block is left.

``with StopSignals(daemon.request_stop).installed(): daemon.run()``
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

import structlog

__all__ = ["STOP_SIGNALS", "StopSignals"]

log = structlog.get_logger(__name__)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP for the life of a ``with installed():`` block."""

    def __init__(self, on_stop: Callable[[str], None], *, repeat_interrupts: bool = True):
        self.on_stop = on_stop
        self.repeat_interrupts = repeat_interrupts
        #: names of the signals received, in order
        self.received: list[str] = []

    def handler(self, signum: int, frame: FrameType | None) -> None:
        """The signal handler: no lock, no log (module doc)."""
        name = signal.Signals(signum).name
        self.received.append(name)
        if len(self.received) > 1 and self.repeat_interrupts:
            raise KeyboardInterrupt
        self.on_stop(name)

    @contextmanager
    def installed(self, enabled: bool = True) -> Iterator[StopSignals]:
        """Install the handlers (only in the main thread, where Python delivers signals, and
        only if ``enabled``); the previous ones are restored on the way out."""
        if not enabled or threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.signal(sig, self.handler) for sig in STOP_SIGNALS}
        try:
            yield self
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)
            if self.received:
                log.info("daemon.signals", received=list(self.received))
