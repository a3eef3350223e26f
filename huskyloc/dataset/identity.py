"""What makes samples belong in one dataset, and whether a capture may write into a folder.

A dataset is one place seen through one camera, its poses in one frame: appending samples of
another world or map, another image size or another pose frame would silently mix two datasets
(the manifest can only describe one of them). :func:`check_target` is the read-only test
``huskyloc capture`` and ``huskyloc sim sample`` run before any device or simulation opens, and
:class:`~huskyloc.dataset.writer.DatasetWriter` runs again itself:

- a path that is a file, or lies under one: :class:`~huskyloc.errors.InputError`;
- an existing folder that is not empty and not a dataset (no ``dataset.yaml``, no
  ``poses.csv``): refused, it is somebody else's data;
- a dataset whose ``dataset.yaml`` or ``poses.csv`` is missing or unreadable: refused with the
  repair command (``dataset check --repair`` rebuilds the manifest from the rows and images;
  guessing here could restart the index and overwrite images);
- a dataset holding samples of another :class:`DatasetIdentity`: :class:`DatasetMismatchError`.

:func:`mixing_evidence` is what ``dataset check`` reports as ``mixed`` for a dataset that was
appended to before these checks existed.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from huskyloc.errors import InputError
from huskyloc.fileio import nearest_existing

__all__ = ["DatasetIdentity", "DatasetMismatchError", "check_target", "jpeg_size", "manifest_identity",
           "mismatches", "mixing_evidence", "place_of_map"]

#: what a fresh folder may already hold: the lock and empty folders an earlier writer made
HARMLESS_ENTRIES = frozenset({".lock", "images", "map", "orphans"})


class DatasetMismatchError(InputError):
    """Appending would mix two datasets (another place, camera size or pose frame)."""


@dataclass(frozen=True)
class DatasetIdentity:
    """The properties every sample of a dataset shares. ``None``: not known (not compared)."""

    #: the world or map name (the stem of ``map/NAME.yaml`` inside the dataset)
    place: str | None = None
    #: image width and height in pixels
    camera: tuple[int, int] | None = None
    #: the frame the stored pose is in: ``base`` or ``camera``
    pose_frame: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"place": self.place, "camera": f"{self.camera[0]}x{self.camera[1]}" if self.camera else None,
                "pose_frame": self.pose_frame}


def place_of_map(value: Any) -> str | None:
    """The place name a manifest's ``map`` entry gives: ``map: map/cabin.yaml`` (sim sample) or
    ``map: {yaml: map/cabin.yaml, ...}`` (capture) -> ``cabin``."""
    if isinstance(value, Mapping):
        value = value.get("yaml") or value.get("path") or value.get("file")
    if isinstance(value, str) and value:
        return Path(value).stem
    return None


def manifest_identity(manifest: Mapping[str, Any]) -> DatasetIdentity:
    """The identity ``dataset.yaml`` records. A manifest without a pose frame is ``base``: every
    writer before the frame was recorded stored the base pose."""
    place = place_of_map(manifest.get("map"))
    world = manifest.get("world")
    if place is None and isinstance(world, Mapping) and isinstance(world.get("name"), str):
        place = str(world["name"])
    camera = None
    cam = manifest.get("camera")
    if isinstance(cam, Mapping):
        width, height = cam.get("width"), cam.get("height")
        if isinstance(width, int) and isinstance(height, int):
            camera = (width, height)
    pose = manifest.get("pose")
    frame = pose.get("frame") if isinstance(pose, Mapping) else None
    return DatasetIdentity(place=place, camera=camera, pose_frame=str(frame) if frame else "base")


def mismatches(recorded: DatasetIdentity, new: DatasetIdentity) -> list[str]:
    """Human-readable differences, only where both sides are known."""
    out = []
    if recorded.place and new.place and recorded.place != new.place:
        out.append(f"world/map: dataset {recorded.place!r}, this run {new.place!r}")
    if recorded.camera and new.camera and recorded.camera != new.camera:
        out.append(f"camera size: dataset {recorded.camera[0]}x{recorded.camera[1]}, "
                   f"this run {new.camera[0]}x{new.camera[1]}")
    if recorded.pose_frame and new.pose_frame and recorded.pose_frame != new.pose_frame:
        out.append(f"pose frame: dataset {recorded.pose_frame!r}, this run {new.pose_frame!r}")
    return out


def _foreign_entries(root: Path) -> list[str]:
    """Entries of a non-dataset folder that a writer would adopt or bury."""
    foreign = []
    for entry in sorted(os.scandir(root), key=lambda e: e.name):
        if entry.name in HARMLESS_ENTRIES:
            if not entry.is_dir():
                continue
            with os.scandir(entry.path) as inner:
                if not any(inner):
                    continue
        foreign.append(entry.name + ("/" if entry.is_dir() else ""))
    return foreign


def _has_rows(poses: Path) -> bool:
    with open(poses, "rb") as handle:
        handle.readline()  # the header
        return any(line.strip() for line in handle)


def check_target(root: str | Path, identity: DatasetIdentity | None = None, *, option: str = "--out") -> bool:
    """May a writer put samples of ``identity`` into ``root``? True when it continues an existing
    dataset, False when it starts a new one; :class:`InputError` (exit 2) naming the file when
    neither is safe. Reads only."""
    from huskyloc.dataset.reader import read_manifest

    path = Path(root)
    existing = nearest_existing(path)
    if not existing.is_dir():
        if existing == path.absolute():
            raise InputError(f"{option} {path}: exists and is not a directory")
        raise InputError(f"{option} {path}: {existing} is a file, not a directory")
    if existing != path.absolute():
        if not os.access(existing, os.W_OK | os.X_OK):
            raise InputError(f"{option} {path}: cannot create it, {existing} is not writable")
        return False
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{option} {path}: not writable")
    manifest_path, poses_path = path / "dataset.yaml", path / "poses.csv"
    if not manifest_path.exists() and not poses_path.exists():
        foreign = _foreign_entries(path)
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise InputError(f"{option} {path}: not empty and not a dataset (no dataset.yaml or poses.csv; "
                             f"holds {shown}): choose a new or empty folder")
        return False
    repair = f"run `huskyloc dataset check {path} --repair` first"
    if not poses_path.is_file():
        raise InputError(f"{poses_path}: missing (the dataset's rows): {repair}")
    if not manifest_path.is_file():
        raise InputError(f"{manifest_path}: missing: {repair}; it rebuilds the manifest from poses.csv "
                         "and images/ (capturing without it could reuse image names)")
    try:
        manifest = read_manifest(path)
    except InputError as exc:
        if "schema_version" in str(exc):
            raise
        raise InputError(f"{exc}: {repair}") from exc
    if identity is not None and _has_rows(poses_path):
        problems = mismatches(manifest_identity(manifest), identity)
        if problems:
            raise DatasetMismatchError(f"{manifest_path}: {'; '.join(problems)}: appending would mix two "
                                       f"datasets; choose another {option}")
    return True


#: start-of-frame markers (baseline, extended, progressive, lossless; not DHT/JPG/DAC)
SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's start-of-frame segment; None if there is none."""
    offset = 2
    while offset + 9 <= len(data):
        if data[offset] != 0xFF:
            return None
        marker = data[offset + 1]
        if marker == 0xFF:  # fill byte
            offset += 1
            continue
        length = int.from_bytes(data[offset + 2:offset + 4], "big")
        if marker in SOF_MARKERS:
            height = int.from_bytes(data[offset + 5:offset + 7], "big")
            width = int.from_bytes(data[offset + 7:offset + 9], "big")
            return width, height
        if marker == 0xDA:  # start of scan: no frame header before it
            return None
        offset += 2 + length
    return None


def mixing_evidence(root: Path, manifest: Mapping[str, Any] | None,
                    image_sizes: Mapping[int, tuple[int, int]]) -> list[tuple[str, str]]:
    """(path, detail) for each sign that samples of different datasets were appended to one:
    images of several sizes (``image_sizes``: row index -> width, height), maps of several
    places under ``map/``, sessions that recorded different identities."""
    found: list[tuple[str, str]] = []
    by_size: dict[tuple[int, int], list[int]] = {}
    for index, size in image_sizes.items():
        by_size.setdefault(size, []).append(index)
    if len(by_size) > 1:
        parts = [f"{w}x{h} ({len(rows)} rows from index {min(rows)})" for (w, h), rows in sorted(by_size.items())]
        found.append(("images", f"{len(by_size)} image sizes: {', '.join(parts)}"))
    map_dir = root / "map"
    places = sorted(p.stem for p in map_dir.glob("*.yaml")) if map_dir.is_dir() else []
    if len(places) > 1:
        found.append(("map", f"map/ holds the maps of {len(places)} places: {', '.join(places)}"))
    sessions = (manifest or {}).get("sessions")
    identities: dict[tuple[Any, ...], list[int]] = {}
    for entry in sessions if isinstance(sessions, list) else []:
        ident = entry.get("identity") if isinstance(entry, Mapping) else None
        if isinstance(ident, Mapping) and entry.get("samples"):
            key = (ident.get("place"), ident.get("camera"), ident.get("pose_frame"))
            identities.setdefault(key, []).append(int(entry.get("session", -1)))
    if len(identities) > 1:
        parts = [f"sessions {', '.join(map(str, s))}: place {k[0]}, camera {k[1]}, pose frame {k[2]}"
                 for k, s in identities.items()]
        found.append(("dataset.yaml", "sessions recorded different identities: " + "; ".join(parts)))
    return found
