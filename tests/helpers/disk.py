"""A disk that fills up: :class:`FullDisk` stands in for the one ``write(2)`` the dataset store
uses (``huskyloc.fileio._os_write``), so everything above it — store, sink, capture daemon,
CLI — runs for real::

    monkeypatch.setattr(fileio, "_os_write", FullDisk(root, after_images=3))
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from pathlib import Path

from huskyloc import fileio

__all__ = ["FullDisk"]


class FullDisk:
    """Writes into ``root`` fail with ENOSPC once ``after_images`` image files were written
    there (only writes to paths ending with ``only``, if given); ``short`` first accepts half
    of the bytes, as a nearly full disk does. Writes outside ``root`` go through untouched."""

    def __init__(self, root: Path, *, after_images: int = 0, only: str | None = None, short: bool = False):
        self.root = str(root.resolve())
        self.after_images = after_images
        self.only = only
        self.short = short
        self.images = 0
        self.real: Callable[[int, bytes], int] = fileio._os_write

    def __call__(self, fd: int, data: bytes) -> int:
        target = os.readlink(f"/proc/self/fd/{fd}")
        if target.startswith(self.root):
            if self.images >= self.after_images and (self.only is None or target.endswith(self.only)):
                if self.short and len(data) > 1:
                    self.short = False
                    return self.real(fd, data[: len(data) // 2])
                raise OSError(errno.ENOSPC, "No space left on device")
            if target.endswith(".jpg.tmp"):
                self.images += 1
        return self.real(fd, data)
