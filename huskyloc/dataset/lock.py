"""The dataset's writer lock: one writer at a time.

:class:`DatasetLock` is an advisory ``flock`` on ``<dataset>/.lock``; the kernel drops it when
the process dies (SIGKILL included), so there are no stale locks. Repair takes it too, and
refuses while a writer holds it.
"""

from __future__ import annotations

import fcntl
import io
import time
from pathlib import Path

from huskyloc.errors import HuskylocError

__all__ = ["LOCK_NAME", "LOCK_WAIT_S", "DatasetBusyError", "DatasetLock", "dataset_lock", "lock_held"]

LOCK_NAME = ".lock"
LOCK_WAIT_S = 1.0


class DatasetBusyError(HuskylocError):
    """Another process is writing the dataset (its lock is held)."""


class DatasetLock:
    """The dataset's writer lock: an advisory ``flock`` on ``<dataset>/.lock``, taken without
    waiting (:class:`DatasetBusyError` if another process holds it)."""

    def __init__(self, root: Path):
        self.root = root
        self._handle: io.BufferedRandom | None = None

    def acquire(self, wait_s: float = 0.0) -> None:
        """Take the lock, retrying for up to ``wait_s`` (a concurrent ``dataset check`` holds
        it for an instant to see whether anybody writes)."""
        handle = open(self.root / LOCK_NAME, "a+b")  # noqa: SIM115 - held until release()
        deadline_s = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline_s:
                    handle.close()
                    raise DatasetBusyError(f"{self.root}: another process is writing this dataset") from None
                time.sleep(0.02)
        self._handle = handle

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()  # closing drops the lock
            self._handle = None

    def __enter__(self) -> DatasetLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def dataset_lock(root: Path) -> DatasetLock:
    """``with dataset_lock(root): ...`` holds the writer lock for the block."""
    return DatasetLock(root)


def lock_held(root: Path) -> bool:
    """True when some process holds the dataset's writer lock now."""
    try:
        with dataset_lock(root):
            return False
    except DatasetBusyError:
        return True
    except OSError:
        return False  # read-only dataset: nobody can be writing it
