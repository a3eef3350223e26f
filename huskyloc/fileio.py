"""Small file helpers shared by the dataset store, its checker and the occupancy map: a YAML
mapping read that names the file in every error, and the durable writes the dataset is made of.

Every byte the dataset store writes goes through :func:`write_all` (one ``os.write`` loop), so
a full disk is seen in one place: :class:`DiskFullError` names the file, and the helpers here
remove their own temporary file before raising. Tests inject ``ENOSPC`` by replacing
:data:`_os_write`, so the whole capture path above it runs for real.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path
from typing import Any

import yaml

from huskyloc.errors import HuskylocError, InputError

__all__ = ["DISK_FULL_EXIT", "DiskFullError", "append_bytes", "atomic_write_bytes", "atomic_write_text",
           "free_bytes", "fsync_dir", "is_disk_full", "nearest_existing", "read_yaml_mapping", "require_free_bytes",
           "write_all", "write_new_file"]

#: exit status of a daemon stopped by a full disk; the capture unit does not restart on it
#: (``RestartPreventExitStatus``): a restart would only fail the same way
DISK_FULL_EXIT = 4
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})

#: the one ``write(2)`` the dataset store uses (tests replace it to fill the disk)
_os_write = os.write


class DiskFullError(HuskylocError):
    """No space left (``ENOSPC``/``EDQUOT``, or free space below the configured floor). The
    message names the path. ``stop_reason`` is what the capture summary reports."""

    exit_code = DISK_FULL_EXIT
    stop_reason = "disk_full"


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """``yaml.safe_load`` of ``path``, which must hold a mapping; InputError naming the file."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text (byte {exc.start})") from exc
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: invalid YAML: {_one_line(exc)}") from exc
    if not isinstance(data, dict):
        raise InputError(f"{path}: top level must be a mapping")
    return data


def _one_line(exc: yaml.YAMLError) -> str:
    """A YAML error as one line: what, and where (PyYAML's own text spans several)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}" if mark is not None else str(problem)


def nearest_existing(path: Path) -> Path:
    """``path`` itself or its closest ancestor that exists."""
    current = path.absolute()
    while not current.exists() and current != current.parent:
        current = current.parent
    return current


def free_bytes(path: Path) -> int:
    """Bytes an unprivileged writer may still use on the filesystem holding ``path`` (or the
    nearest ancestor that exists)."""
    stat = os.statvfs(nearest_existing(path))
    return stat.f_bavail * stat.f_frsize


def require_free_bytes(path: Path, min_bytes: float, explain: str) -> None:
    """:class:`DiskFullError` when the filesystem holding ``path`` has less than ``min_bytes``
    free (a floor of 0 or less checks nothing); ``explain`` completes the message after
    ``PATH: N MB free, ``."""
    if min_bytes <= 0:
        return
    free = free_bytes(path)
    if free < min_bytes:
        raise DiskFullError(f"{path}: {free / 1e6:.1f} MB free, {explain}")


def write_all(fd: int, data: bytes, path: Path) -> None:
    """Write every byte of ``data`` to ``fd``; a full disk (an error or a short write that
    makes no progress) is :class:`DiskFullError` naming ``path``."""
    view = memoryview(data)
    while view:
        try:
            written = _os_write(fd, view)
        except OSError as exc:
            if is_disk_full(exc):
                raise DiskFullError(f"{path}: no space left on device") from None
            raise
        if written <= 0:
            raise DiskFullError(f"{path}: no space left on device (short write)")
        view = view[written:]


def fsync_dir(path: Path) -> None:
    """Make a rename or a new entry in ``path`` durable (POSIX needs the directory synced)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync(fd: int, path: Path) -> None:
    try:
        os.fsync(fd)
    except OSError as exc:  # delayed allocation: a full disk may first show at fsync
        if is_disk_full(exc):
            raise DiskFullError(f"{path}: no space left on device") from None
        raise


def write_new_file(path: Path, data: bytes, *, fsync: bool = True) -> None:
    """Create ``path`` (it must not exist) holding ``data``, fsynced when asked; on any failure
    the partial file is removed."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        try:
            write_all(fd, data, path)
            if fsync:
                _fsync(fd, path)
        finally:
            os.close(fd)
    except BaseException:
        path.unlink(missing_ok=True)
        raise


def append_bytes(fd: int, data: bytes, path: Path, *, fsync: bool = True) -> None:
    """Append ``data`` to the ``O_APPEND`` file ``fd`` whole or not at all: after a failure the
    file is cut back to its previous length, so no torn line is left behind."""
    size_before = os.fstat(fd).st_size
    try:
        write_all(fd, data, path)
        if fsync:
            _fsync(fd, path)
    except BaseException:
        with contextlib.suppress(OSError):  # else the torn line stays; readers and repair handle it
            os.ftruncate(fd, size_before)
        raise


def atomic_write_bytes(path: Path, data: bytes, *, fsync: bool = True) -> None:
    """Replace ``path`` with ``data`` through ``.NAME.tmp`` beside it (written, fsynced, renamed,
    the directory fsynced; both syncs skipped when ``fsync`` is false): readers and a crash see
    the old file or the new, never half. A failure (a full disk) leaves the old file and no
    temporary one."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.unlink(missing_ok=True)  # a leftover of a crash: never a complete write
    write_new_file(tmp, data, fsync=fsync)
    try:
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if fsync:
        fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8, byte for byte (no newline translation),
    so CSV rows keep their own line ends."""
    atomic_write_bytes(path, text.encode("utf-8"))
