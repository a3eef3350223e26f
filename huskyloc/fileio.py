"""Small file helpers shared by the dataset store, its checker and the occupancy map: a YAML
mapping read that names the file in every error, and a crash-safe whole-file write."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from huskyloc.errors import InputError

__all__ = ["atomic_write_text", "fsync_dir", "read_yaml_mapping"]


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """``yaml.safe_load`` of ``path``, which must hold a mapping; InputError naming the file."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: invalid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise InputError(f"{path}: top level must be a mapping")
    return data


def fsync_dir(path: Path) -> None:
    """Make a rename or a new entry in ``path`` durable (POSIX needs the directory synced)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    """Replace ``path`` with ``text``: readers and a crash see the old file or the new, never half.
    Written byte for byte (no newline translation), so CSV rows keep their own line ends."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)
