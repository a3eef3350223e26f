"""Polling for a condition a background thread or another process brings about."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["renew_until", "wait_until"]


def wait_until(predicate: Callable[[], object], timeout_s: float = 3.0, poll_s: float = 0.01) -> bool:
    """True as soon as ``predicate()`` is truthy; after ``timeout_s`` its last answer, once more."""
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())


def renew_until(send: Callable[[], object], done: Callable[[], bool], timeout_s: float, period_s: float) -> bool:
    """Call ``send()`` every ``period_s`` (as a caller's control loop renews a command) until
    ``done()``; False once ``timeout_s`` has passed without it (no real-time margin: a loaded
    machine only makes it take longer)."""
    deadline_s = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline_s:
            return False
        send()
        time.sleep(period_s)
    return True
