"""Crash-safe dataset storage.

Write order per sample (DESIGN.md §5): the JPEG goes to ``images/.NNNNNN.jpg.tmp``, is
fsynced and renamed to ``images/NNNNNN.jpg`` (and the directory fsynced), *then* its row is
appended to ``poses.csv`` and flushed + fsynced. A crash therefore costs at most the sample
in flight: an orphan image without a row, or a torn last row, both of which
``huskyloc dataset check --repair`` mends.

Schema 2 adds ``image_crc32`` to each row (the CRC-32 of the JPEG bytes written for it), so
``dataset check`` can tell a row's own image from another one under the same name. Schema 1
datasets (no such column) are read as before and stay schema 1 when continued.

Never an overwrite: the next index is one past every index in use on disk — rows, images,
``.tmp`` leftovers and ``orphans/`` — whatever ``dataset.yaml`` says, and a writer refuses a
dataset whose manifest is missing (:func:`~huskyloc.dataset.identity.check_target`). A full
disk is :class:`~huskyloc.fileio.DiskFullError`: the sample in flight is taken back whole
(no ``.tmp``, no image without a row, no torn row).

One writer at a time: :class:`DatasetWriter` holds the writer lock
(:mod:`huskyloc.dataset.lock`, re-exported here) for its lifetime, and repair refuses to run
while it is held.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import time
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import structlog
import yaml

from huskyloc.dataset.identity import DatasetIdentity, check_target
from huskyloc.dataset.lock import LOCK_NAME, LOCK_WAIT_S, DatasetBusyError, DatasetLock, dataset_lock, lock_held
from huskyloc.errors import HuskylocError, InputError
from huskyloc.fileio import (
    DiskFullError,
    append_bytes,
    atomic_write_text,
    fsync_dir,
    read_yaml_mapping,
    require_free_bytes,
    write_new_file,
)

__all__ = [
    "LOCK_NAME",
    "ORPHANS_DIR",
    "POSES_COLUMNS",
    "POSES_COLUMNS_V1",
    "SCHEMA_VERSION",
    "SUPPORTED_SCHEMAS",
    "Dataset",
    "DatasetBusyError",
    "DatasetLock",
    "DatasetWriter",
    "Sample",
    "SampleRow",
    "TornRowError",
    "columns_of_header",
    "dataset_lock",
    "image_crc32",
    "iter_rows",
    "lock_held",
    "parse_line",
    "read_dataset",
    "read_manifest",
]

log = structlog.get_logger(__name__)

SCHEMA_VERSION = 2
#: schema 1 (no per-row image checksum): still read, and continued in its own format
POSES_COLUMNS_V1 = ("index", "image", "t_unix_s", "t_mono_s", "x_m", "y_m", "yaw_rad", "mode",
                    "session", "pose_gap_s")
POSES_COLUMNS = (*POSES_COLUMNS_V1, "image_crc32")
SUPPORTED_SCHEMAS = {1: POSES_COLUMNS_V1, 2: POSES_COLUMNS}
#: any file name that holds (or held) sample NNNNNN: the image, its .tmp, a repair's orphan copy
INDEX_NAME = re.compile(r"^\.?(\d+)\.jpg")
JPEG_QUALITY = 90
#: where repair moves images no row refers to (never deleted)
ORPHANS_DIR = "orphans"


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


@dataclass(frozen=True, slots=True)
class SampleRow:
    """One row of ``poses.csv``."""

    index: int
    image: str
    t_unix_s: float
    t_mono_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    mode: str
    session: int
    pose_gap_s: float
    #: CRC-32 of the image file written for this row, 8 hex digits (None: a schema-1 row)
    image_crc32: str | None = None

    def to_csv(self) -> list[str]:
        fields = [str(self.index), self.image, f"{self.t_unix_s:.6f}", f"{self.t_mono_s:.6f}",
                  f"{self.x_m:.6f}", f"{self.y_m:.6f}", f"{self.yaw_rad:.6f}", self.mode,
                  str(self.session), f"{self.pose_gap_s:.6f}"]
        return fields if self.image_crc32 is None else [*fields, self.image_crc32]

    @classmethod
    def from_csv(cls, fields: Mapping[str, str]) -> SampleRow:
        """Parse one row; raises ValueError (with the column) on a bad value."""
        def number(name: str) -> float:
            value = float(fields[name])
            if not math.isfinite(value):
                raise ValueError(f"{name}: not finite")
            return value
        crc = fields.get("image_crc32")
        if crc is not None and not re.fullmatch(r"[0-9a-f]{8}", crc):
            raise ValueError(f"image_crc32: expected 8 hex digits, got {crc!r}")
        return cls(index=int(fields["index"]), image=fields["image"],
                   t_unix_s=number("t_unix_s"), t_mono_s=number("t_mono_s"),
                   x_m=number("x_m"), y_m=number("y_m"), yaw_rad=number("yaw_rad"),
                   mode=fields["mode"], session=int(fields["session"]),
                   pose_gap_s=number("pose_gap_s"), image_crc32=crc)


def image_crc32(data: bytes) -> str:
    """The checksum a schema-2 row stores for its image's bytes."""
    return f"{zlib.crc32(data) & 0xFFFFFFFF:08x}"


def columns_of_header(line: str) -> tuple[str, ...] | None:
    """The columns ``poses.csv``'s first line declares, if it is one of ours."""
    header = line.rstrip("\r\n")
    return next((cols for cols in SUPPORTED_SCHEMAS.values() if header == ",".join(cols)), None)


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset: its manifest and its rows, in order."""

    root: Path
    manifest: dict[str, Any]
    rows: tuple[SampleRow, ...]

    @property
    def name(self) -> str:
        return str(self.manifest.get("name", self.root.name))

    def image_path(self, row: SampleRow) -> Path:
        return self.root / row.image

    def load_image(self, row: SampleRow) -> npt.NDArray[np.uint8]:
        import cv2

        image = cv2.imread(str(self.image_path(row)), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"{self.image_path(row)}: cannot read image (row {row.index})")
        return np.asarray(image, dtype=np.uint8)

    def poses(self) -> npt.NDArray[np.float64]:
        """(N, 3) array of x_m, y_m, yaw_rad."""
        return np.array([[r.x_m, r.y_m, r.yaw_rad] for r in self.rows], dtype=np.float64).reshape(-1, 3)

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max): the manifest's, else the samples' extent."""
        bounds = self.manifest.get("bounds")
        if isinstance(bounds, Mapping) and {"x_min", "y_min", "x_max", "y_max"} <= set(bounds):
            return (float(bounds["x_min"]), float(bounds["y_min"]),
                    float(bounds["x_max"]), float(bounds["y_max"]))
        poses = self.poses()
        if len(poses) == 0:
            raise InputError(f"{self.root}: no samples and no bounds in dataset.yaml")
        return (float(poses[:, 0].min()), float(poses[:, 1].min()),
                float(poses[:, 0].max()), float(poses[:, 1].max()))


def read_manifest(root: Path) -> dict[str, Any]:
    path = root / "dataset.yaml"
    data = read_yaml_mapping(path)
    version = data.get("schema_version")
    if version not in SUPPORTED_SCHEMAS:
        raise InputError(f"{path}: schema_version: expected one of {sorted(SUPPORTED_SCHEMAS)}, got {version!r}")
    return data


def iter_rows(root: Path, *, strict: bool = True) -> Iterator[tuple[int, SampleRow | None, str]]:
    """Yield (line number, row or None if unparsable, raw line) for every data line."""
    path = root / "poses.csv"
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    lines = text.splitlines(keepends=True)
    columns = columns_of_header(lines[0]) if lines else None
    if columns is None:
        raise InputError(f"{path}: line 1: expected header {','.join(POSES_COLUMNS)}")
    for number, line in enumerate(lines[1:], start=2):
        try:
            row = parse_line(line, columns)
        except TornRowError:
            # the last line of a crashed writer; a complete row always ends with a newline
            yield number, None, line
            continue
        except ValueError:
            if strict:
                raise InputError(f"{path}: line {number}: bad row {line.strip()!r}") from None
            yield number, None, line
            continue
        yield number, row, line


class TornRowError(ValueError):
    """A row cut short by a crash: no newline, or the wrong number of fields."""


def parse_line(line: str, columns: tuple[str, ...] = POSES_COLUMNS) -> SampleRow:
    """One data line of ``poses.csv`` (with its newline) -> row, ``columns`` from its header.
    Raises :class:`TornRowError` for a row cut short and ValueError (naming the column) for a bad one."""
    if not line.endswith("\n"):
        raise TornRowError("unterminated row")  # the append in flight
    if "\x00" in line and not line.strip("\x00\r\n"):
        raise TornRowError("NUL-filled row")  # blocks never written before a power cut
    if not line.strip():
        raise ValueError("empty line")
    values = next(csv.reader([line]))
    if len(values) != len(columns):
        raise TornRowError(f"{len(values)} fields instead of {len(columns)}")
    try:
        return SampleRow.from_csv(dict(zip(columns, values, strict=True)))
    except KeyError as exc:
        raise ValueError(f"missing {exc}") from None


def read_dataset(root: str | Path) -> Dataset:
    """Load a dataset; a torn last row (crash mid-append) is ignored, anything else that is
    wrong raises :class:`InputError` naming the file and line."""
    path = Path(root)
    manifest = read_manifest(path)
    rows: list[SampleRow] = []
    pending_torn: int | None = None
    for number, row, _line in iter_rows(path, strict=False):
        if pending_torn is not None:
            raise InputError(f"{path / 'poses.csv'}: line {pending_torn}: torn or bad row "
                             "(run `huskyloc dataset check --repair`)")
        if row is None:
            pending_torn = number
            continue
        rows.append(row)
    return Dataset(root=path, manifest=manifest, rows=tuple(rows))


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
        tmp = final.with_name(f".{final.name}.tmp")
        write_new_file(tmp, data, fsync=self.fsync)
        try:
            os.replace(tmp, final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        row = SampleRow(index=index, image=name,
                        t_unix_s=sample.t_unix_s if sample.t_unix_s is not None else time.time(),
                        t_mono_s=sample.t_mono_s, x_m=sample.x_m, y_m=sample.y_m,
                        yaw_rad=sample.yaw_rad, mode=self.mode, session=self.session,
                        pose_gap_s=sample.pose_gap_s,
                        image_crc32=image_crc32(data) if "image_crc32" in self.columns else None)
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(row.to_csv())
        try:
            if self.fsync:
                fsync_dir(final.parent)
            # one write() call per row keeps a torn row to the single line in flight
            append_bytes(self._poses_fd, buffer.getvalue().encode("utf-8"), self.root / "poses.csv",
                         fsync=self.fsync)
        except BaseException:
            final.unlink(missing_ok=True)  # ours, and now without a row: take the sample back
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
