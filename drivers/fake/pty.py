"""A pseudo-terminal pair for serial fakes: the fake writes and reads the master side, the
driver under test opens the slave path with ``serial.serial_for_url`` like a real port.

``hang_up()`` closes both ends (a USB unplug: the driver's reads fail); ``reopen()`` makes a
fresh pair and, when a stable ``link_path`` was given, re-points that symlink at the new slave
(as udev re-creates ``/dev/marvelmind`` on replug).
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import tty
from pathlib import Path

__all__ = ["PtyPair"]


class PtyPair:
    """Master/slave pseudo-terminal with the slave in raw mode."""

    def __init__(self, link_path: str | Path | None = None):
        self.link_path = Path(link_path) if link_path is not None else None
        self.master_fd = -1
        self._slave_fd = -1
        self.slave_path = ""
        self._open()

    def _open(self) -> None:
        master_fd, slave_fd = os.openpty()
        # raw: no echo, no CR/LF translation, every byte value passes through unchanged
        tty.setraw(slave_fd, termios.TCSANOW)
        self.master_fd, self._slave_fd = master_fd, slave_fd
        self.slave_path = os.ttyname(slave_fd)
        if self.link_path is not None:
            tmp = self.link_path.with_name(f".{self.link_path.name}.tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.slave_path)
            os.replace(tmp, self.link_path)

    @property
    def path(self) -> str:
        """What a driver should open: the stable link if there is one, else the slave."""
        return str(self.link_path) if self.link_path is not None else self.slave_path

    @property
    def is_open(self) -> bool:
        return self.master_fd >= 0

    def write(self, data: bytes) -> int:
        """Write all of ``data`` to the master; returns the bytes written (0 if hung up)."""
        if self.master_fd < 0:
            return 0
        view = memoryview(data)
        written = 0
        while written < len(view):
            try:
                written += os.write(self.master_fd, view[written:])
            except BlockingIOError:
                select.select([], [self.master_fd], [], 0.05)
            except OSError:
                return written
        return written

    def read(self, timeout_s: float, max_bytes: int = 4096) -> bytes:
        """Bytes the driver sent, or b"" after ``timeout_s``."""
        if self.master_fd < 0:
            return b""
        ready, _, _ = select.select([self.master_fd], [], [], timeout_s)
        if not ready:
            return b""
        try:
            return os.read(self.master_fd, max_bytes)
        except OSError:
            return b""

    def hang_up(self) -> None:
        """Close both ends, as when the USB device is unplugged."""
        for fd in (self.master_fd, self._slave_fd):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master_fd = self._slave_fd = -1
        if self.link_path is not None:
            self.link_path.unlink(missing_ok=True)

    def reopen(self) -> None:
        """A new pair (the device came back)."""
        self.hang_up()
        self._open()

    def close(self) -> None:
        self.hang_up()

    def __enter__(self) -> PtyPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
