"""Polling for a condition a background thread or another process brings about."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["wait_until"]


def wait_until(predicate: Callable[[], object], timeout_s: float = 3.0, poll_s: float = 0.01) -> bool:
    """True as soon as ``predicate()`` is truthy; after ``timeout_s`` its last answer, once more."""
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())
