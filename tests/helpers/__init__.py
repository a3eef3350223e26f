"""Helpers shared by the test suites (importable as ``helpers``: pytest puts ``tests/`` on the
path for the root ``conftest.py``)."""

from helpers.clocks import WarpClock
from helpers.processes import reap
from helpers.waiting import wait_until

__all__ = ["WarpClock", "reap", "wait_until"]
