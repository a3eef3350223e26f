"""Crash-safe appending to a dataset directory: :class:`DatasetWriter`.

Write order per sample (DESIGN.md §5): the JPEG goes to ``images/.NNNNNN.jpg.tmp``, is
fsynced and renamed to ``images/NNNNNN.jpg`` (and the directory fsynced,
:func:`~huskyloc.fileio.atomic_write_bytes`), *then* its row is appended to ``poses.csv`` and
flushed + fsynced. A crash therefore costs at most the sample in flight: an orphan image
without a row, or a torn last row, both of which ``huskyloc dataset check --repair`` mends.

Never an overwrite: the next index is one past every index in use on disk — rows, images,
``.tmp`` leftovers and ``orphans/`` — whatever ``dataset.yaml`` says, and a writer refuses a
dataset whose manifest is missing (:func:`~huskyloc.dataset.identity.check_target`). A full
disk is :class:`~huskyloc.fileio.DiskFullError`: the sample in flight is taken back whole
(no ``.tmp``, no image without a row, no torn row).

One writer at a time: :class:`DatasetWriter` holds the writer lock
(:mod:`huskyloc.dataset.lock`) for its lifetime, and repair refuses to run while it is held.
"""

from __future__ import annotations

import csv
import io
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog
import yaml

from huskyloc.dataset.identity import DatasetIdentity, check_target
from huskyloc.dataset.layout import (
    INDEX_NAME,
    ORPHANS_DIR,
    POSES_COLUMNS,
    SCHEMA_VERSION,
    SampleRow,
    columns_of_header,
    image_crc32,
)
from huskyloc.dataset.lock import LOCK_WAIT_S, DatasetLock
from huskyloc.dataset.reader import iter_rows, read_manifest
from huskyloc.errors import HuskylocError, InputError
from huskyloc.fileio import DiskFullError, append_bytes, atomic_write_bytes, atomic_write_text, require_free_bytes

__all__ = ["JPEG_QUALITY", "DatasetWriter", "Sample"]

log = structlog.get_logger(__name__)

JPEG_QUALITY = 90


@dataclass(frozen=True, slots=True)
class Sample:
    """What a producer hands the writer: an image and its ground-truth pose."""

    image_bgr: npt.NDArray[np.uint8]
    x_m: float
    y_m: float
    yaw_rad: float
    t_mono_s: float
    pose_gap_s: float = 0.0
    t_unix_s: float | None = None


class DatasetWriter:
    """Appends samples to a dataset directory, opening a new session each time.

    ``with DatasetWriter(path, mode="random-walk", name=..., manifest=...) as w:
    w.append(sample)``. An existing dataset is continued (its index and sessions carry on);
    nothing is ever overwritten. ``identity``: what this run's samples are (place, camera size,
    pose frame); a dataset holding other samples is refused
    (:class:`~huskyloc.dataset.identity.DatasetMismatchError`). ``min_free_bytes``: below this
    much free space :meth:`append` writes nothing and raises :class:`DiskFullError`.
    """

    def __init__(self, root: str | Path, *, mode: str, name: str | None = None,
                 manifest: Mapping[str, Any] | None = None, jpeg_quality: int = JPEG_QUALITY,
                 fsync: bool = True, identity: DatasetIdentity | None = None, min_free_bytes: int = 0):
        self.root = Path(root)
        self.mode = mode
        self._name = name
        self._extra_manifest = dict(manifest or {})
        self.jpeg_quality = jpeg_quality
        self.fsync = fsync
        self.identity = identity
        self.min_free_bytes = min_free_bytes
        #: False when the closing manifest update could not be written (a full disk)
        self.manifest_written = True
        check_target(self.root, identity)
        (self.root / "images").mkdir(parents=True, exist_ok=True)
        self._lock = DatasetLock(self.root)
        self._lock.acquire(wait_s=LOCK_WAIT_S)  # held until close()
        self._poses_fd: int | None = None
        try:
            check_target(self.root, identity)  # again, now that no other writer can change it
            self._open()
        except BaseException:
            self._lock.release()
            raise

    def _used_indices(self, rows: list[SampleRow], bad_lines: list[str]) -> int:
        """One past the highest index any row (even one that does not parse), image, leftover
        or orphan on disk uses."""
        used = [r.index for r in rows]
        used += [int(m.group(1)) for r in rows if (m := INDEX_NAME.match(Path(r.image).name))]
        used += [int(m.group(1)) for line in bad_lines if (m := re.match(r"\s*(\d+),", line))]
        for folder in ("images", ORPHANS_DIR):
            if (self.root / folder).is_dir():
                used += [int(m.group(1)) for entry in os.scandir(self.root / folder)
                         if (m := INDEX_NAME.match(entry.name))]
        return max(used, default=-1) + 1

    def _open(self) -> None:
        manifest_path = self.root / "dataset.yaml"
        poses_path = self.root / "poses.csv"
        if poses_path.exists():
            with open(poses_path, encoding="utf-8", errors="replace") as handle:
                columns = columns_of_header(handle.readline())
            if columns is None:
                raise InputError(f"{poses_path}: line 1: expected header {','.join(POSES_COLUMNS)}")
            parsed = [(row, line) for _, row, line in iter_rows(self.root, strict=False)]
            existing = [row for row, _ in parsed if row is not None]
            bad_lines = [line for row, line in parsed if row is None]
        else:
            columns, existing, bad_lines = POSES_COLUMNS, [], []
        self.columns = columns
        if manifest_path.exists():
            self.manifest = read_manifest(self.root)
        else:  # a new dataset: check_target refused a dataset that lost its manifest
            self.manifest = {"schema_version": SCHEMA_VERSION,
                             "name": self._name or self.root.resolve().name,
                             "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                             "sessions": []}
        self.next_index = self._used_indices(existing, bad_lines)
        for key, value in self._extra_manifest.items():
            if key not in ("schema_version", "sessions", "created"):
                self.manifest[key] = value
        sessions = list(self.manifest.get("sessions") or [])
        recorded = [int(s.get("session", 0)) for s in sessions if isinstance(s, Mapping)]
        self.session = max([*recorded, *(r.session for r in existing)], default=-1) + 1
        entry: dict[str, Any] = {"session": self.session, "mode": self.mode,
                                 "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "samples": 0}
        if self.identity is not None:
            entry["identity"] = self.identity.as_dict()  # lets `dataset check` see a mixed dataset
        sessions.append(entry)
        self.manifest["sessions"] = sessions
        self.samples_written = 0
        if not poses_path.exists():
            atomic_write_text(poses_path, ",".join(columns) + "\n")
        self._repair_unterminated_tail(poses_path)
        self._write_manifest()
        self._poses_fd = os.open(poses_path, os.O_WRONLY | os.O_APPEND)

    @staticmethod
    def _repair_unterminated_tail(poses_path: Path) -> None:
        """A torn last line would glue onto our first row: cut it before appending."""
        with open(poses_path, "rb+") as handle:
            data = handle.read()
            if data and not data.endswith(b"\n"):
                handle.truncate(data.rfind(b"\n") + 1)

    def _write_manifest(self) -> None:
        text = yaml.safe_dump(self.manifest, sort_keys=False)
        atomic_write_text(self.root / "dataset.yaml", text)

    def _check_free_space(self) -> None:
        require_free_bytes(self.root, self.min_free_bytes,
                           f"below the {self.min_free_bytes / 1e6:.0f} MB floor (capture.min_free_mb)")

    def _free_index(self) -> int:
        """``next_index``, or past it while its name is taken (never reached under the lock
        unless something outside huskyloc writes images; never overwrite it either way)."""
        index = self.next_index
        while (self.root / f"images/{index:06d}.jpg").exists() or (self.root / f"images/.{index:06d}.jpg.tmp").exists():
            index += 1
        return index

    def append(self, sample: Sample) -> SampleRow:
        """Write the image durably, then its row. Returns the row written. On any failure
        (:class:`DiskFullError` for a full disk) nothing of the sample stays on disk."""
        import cv2

        if self._poses_fd is None:
            raise HuskylocError(f"{self.root}: writer is closed")
        self._check_free_space()
        index = self._free_index()
        name = f"images/{index:06d}.jpg"
        ok, encoded = cv2.imencode(".jpg", sample.image_bgr,
                                   [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality])
        if not ok:
            raise InputError(f"{self.root / name}: JPEG encoding failed")
        data = encoded.tobytes()
        final = self.root / name
        try:
            # fsync (the image, then its directory) before the row: a row never names a lost image
            atomic_write_bytes(final, data, fsync=self.fsync)
            row = SampleRow(index=index, image=name,
                            t_unix_s=sample.t_unix_s if sample.t_unix_s is not None else time.time(),
                            t_mono_s=sample.t_mono_s, x_m=sample.x_m, y_m=sample.y_m,
                            yaw_rad=sample.yaw_rad, mode=self.mode, session=self.session,
                            pose_gap_s=sample.pose_gap_s,
                            image_crc32=image_crc32(data) if "image_crc32" in self.columns else None)
            buffer = io.StringIO()
            csv.writer(buffer, lineterminator="\n").writerow(row.to_csv())
            # one write() call per row keeps a torn row to the single line in flight
            append_bytes(self._poses_fd, buffer.getvalue().encode("utf-8"), self.root / "poses.csv",
                         fsync=self.fsync)
        except BaseException:
            final.unlink(missing_ok=True)  # ours (its index was free), now without a row: take the sample back
            raise
        self.next_index = index + 1
        self.samples_written += 1
        return row

    def update_manifest(self, **fields: Any) -> None:
        """Set top-level manifest keys (bounds, camera, map, ...) and rewrite it atomically."""
        self.manifest.update(fields)
        self._write_manifest()

    def close(self) -> None:
        """Close the session and record its sample count. A full disk does not raise here (the
        samples are safe; only the count is stale, which `dataset check --repair` sets)."""
        if self._poses_fd is None:
            return
        try:
            os.close(self._poses_fd)
            self._poses_fd = None
            self.manifest["sessions"][-1]["samples"] = self.samples_written
            self.manifest["sessions"][-1]["ended"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            try:
                self._write_manifest()
            except DiskFullError as exc:
                self.manifest_written = False
                log.warning("dataset.manifest_not_updated", path=str(self.root / "dataset.yaml"), error=str(exc),
                            samples=self.samples_written)
        finally:
            self._lock.release()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
