"""Helpers shared by the test suites (importable as ``helpers``: pytest puts ``tests/`` on the
path for the root ``conftest.py``)."""

from helpers.waiting import wait_until

__all__ = ["wait_until"]
