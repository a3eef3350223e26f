"""Helpers shared by the test suites (importable as ``helpers``: pytest puts ``tests/`` on the
path for the root ``conftest.py``)."""

from helpers.clocks import ScriptedClock, WarpClock
from helpers.processes import reap
from helpers.waiting import renew_until, wait_until

__all__ = ["ScriptedClock", "WarpClock", "reap", "renew_until", "wait_until"]
