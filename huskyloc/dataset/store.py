"""Crash-safe dataset storage.

Write order per sample (DESIGN.md §5): the JPEG goes to ``images/.NNNNNN.jpg.tmp``, is
fsynced and renamed to ``images/NNNNNN.jpg`` (and the directory fsynced), *then* its row is
appended to ``poses.csv`` and flushed + fsynced. A crash therefore costs at most the sample
in flight: an orphan image without a row, or a torn last row, both of which
``huskyloc dataset check --repair`` mends.

One writer at a time: :class:`DatasetWriter` holds an advisory ``flock`` on ``<dataset>/.lock``
for its lifetime (the kernel drops it when the process dies, even by SIGKILL), and repair
refuses to run while it is held.
"""

from __future__ import annotations

import csv
import fcntl
import io
import math
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from huskyloc.errors import HuskylocError, InputError
from huskyloc.fileio import atomic_write_text, fsync_dir, read_yaml_mapping

__all__ = [
    "LOCK_NAME",
    "ORPHANS_DIR",
    "POSES_COLUMNS",
    "SCHEMA_VERSION",
    "Dataset",
    "DatasetBusyError",
    "DatasetLock",
    "DatasetWriter",
    "Sample",
    "SampleRow",
    "TornRowError",
    "dataset_lock",
    "iter_rows",
    "lock_held",
    "parse_line",
    "read_dataset",
    "read_manifest",
]

SCHEMA_VERSION = 1
POSES_COLUMNS = ("index", "image", "t_unix_s", "t_mono_s", "x_m", "y_m", "yaw_rad", "mode",
                 "session", "pose_gap_s")
JPEG_QUALITY = 90
LOCK_NAME = ".lock"
LOCK_WAIT_S = 1.0
#: where repair moves images no row refers to (never deleted)
ORPHANS_DIR = "orphans"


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

    def to_csv(self) -> list[str]:
        return [str(self.index), self.image, f"{self.t_unix_s:.6f}", f"{self.t_mono_s:.6f}",
                f"{self.x_m:.6f}", f"{self.y_m:.6f}", f"{self.yaw_rad:.6f}", self.mode,
                str(self.session), f"{self.pose_gap_s:.6f}"]

    @classmethod
    def from_csv(cls, fields: Mapping[str, str]) -> SampleRow:
        """Parse one row; raises ValueError (with the column) on a bad value."""
        def number(name: str) -> float:
            value = float(fields[name])
            if not math.isfinite(value):
                raise ValueError(f"{name}: not finite")
            return value
        return cls(index=int(fields["index"]), image=fields["image"],
                   t_unix_s=number("t_unix_s"), t_mono_s=number("t_mono_s"),
                   x_m=number("x_m"), y_m=number("y_m"), yaw_rad=number("yaw_rad"),
                   mode=fields["mode"], session=int(fields["session"]),
                   pose_gap_s=number("pose_gap_s"))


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
    if version != SCHEMA_VERSION:
        raise InputError(f"{path}: schema_version: expected {SCHEMA_VERSION}, got {version!r}")
    return data


def iter_rows(root: Path, *, strict: bool = True) -> Iterator[tuple[int, SampleRow | None, str]]:
    """Yield (line number, row or None if unparsable, raw line) for every data line."""
    path = root / "poses.csv"
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    lines = text.splitlines(keepends=True)
    if not lines or lines[0].strip() != ",".join(POSES_COLUMNS):
        raise InputError(f"{path}: line 1: expected header {','.join(POSES_COLUMNS)}")
    for number, line in enumerate(lines[1:], start=2):
        try:
            row = parse_line(line)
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


def parse_line(line: str) -> SampleRow:
    """One data line of ``poses.csv`` (with its newline) -> row. Raises
    :class:`TornRowError` for a row cut short and ValueError (naming the column) for a bad one."""
    if not line.endswith("\n"):
        raise TornRowError("unterminated row")  # the append in flight
    if "\x00" in line and not line.strip("\x00\r\n"):
        raise TornRowError("NUL-filled row")  # blocks never written before a power cut
    if not line.strip():
        raise ValueError("empty line")
    values = next(csv.reader([line]))
    if len(values) != len(POSES_COLUMNS):
        raise TornRowError(f"{len(values)} fields instead of {len(POSES_COLUMNS)}")
    try:
        return SampleRow.from_csv(dict(zip(POSES_COLUMNS, values, strict=True)))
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

    ``with DatasetWriter(path, mode="random-walk", name=..., extra_manifest=...) as w:
    w.append(sample)``. An existing dataset is continued (its index and sessions carry on);
    nothing is ever overwritten.
    """

    def __init__(self, root: str | Path, *, mode: str, name: str | None = None,
                 manifest: Mapping[str, Any] | None = None, jpeg_quality: int = JPEG_QUALITY,
                 fsync: bool = True):
        self.root = Path(root)
        self.mode = mode
        self._name = name
        self._extra_manifest = dict(manifest or {})
        self.jpeg_quality = jpeg_quality
        self.fsync = fsync
        (self.root / "images").mkdir(parents=True, exist_ok=True)
        self._lock = DatasetLock(self.root)
        self._lock.acquire(wait_s=LOCK_WAIT_S)  # held until close()
        try:
            self._open()
        except BaseException:
            self._lock.release()
            raise

    def _open(self) -> None:
        manifest_path = self.root / "dataset.yaml"
        poses_path = self.root / "poses.csv"
        if manifest_path.exists():
            self.manifest = read_manifest(self.root)
            existing = [row for _, row, _ in iter_rows(self.root, strict=False) if row is not None]
            self.next_index = max((r.index for r in existing), default=-1) + 1
            # never reuse an image name, even one whose row was lost
            taken = [int(p.stem) for folder in ("images", ORPHANS_DIR)
                     for p in (self.root / folder).glob("*.jpg") if p.stem.isdigit()]
            self.next_index = max([self.next_index, *(t + 1 for t in taken)])
        else:
            self.manifest = {"schema_version": SCHEMA_VERSION,
                             "name": self._name or self.root.resolve().name,
                             "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                             "sessions": []}
            self.next_index = 0
        for key, value in self._extra_manifest.items():
            if key not in ("schema_version", "sessions", "created"):
                self.manifest[key] = value
        sessions = list(self.manifest.get("sessions") or [])
        self.session = max((int(s.get("session", 0)) for s in sessions), default=-1) + 1
        sessions.append({"session": self.session, "mode": self.mode,
                         "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                         "samples": 0})
        self.manifest["sessions"] = sessions
        self.samples_written = 0
        if not poses_path.exists():
            atomic_write_text(poses_path, ",".join(POSES_COLUMNS) + "\n")
        self._repair_unterminated_tail(poses_path)
        self._write_manifest()
        self._poses = open(poses_path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._csv = csv.writer(self._poses, lineterminator="\n")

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

    def append(self, sample: Sample) -> SampleRow:
        """Write the image durably, then its row. Returns the row written."""
        import cv2

        index = self.next_index
        name = f"images/{index:06d}.jpg"
        ok, encoded = cv2.imencode(".jpg", sample.image_bgr,
                                   [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality])
        if not ok:
            raise InputError(f"{self.root / name}: JPEG encoding failed")
        final = self.root / name
        tmp = final.with_name(f".{final.name}.tmp")
        with open(tmp, "wb") as handle:
            handle.write(encoded.tobytes())
            if self.fsync:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, final)
        if self.fsync:
            fsync_dir(final.parent)
        row = SampleRow(index=index, image=name,
                        t_unix_s=sample.t_unix_s if sample.t_unix_s is not None else time.time(),
                        t_mono_s=sample.t_mono_s, x_m=sample.x_m, y_m=sample.y_m,
                        yaw_rad=sample.yaw_rad, mode=self.mode, session=self.session,
                        pose_gap_s=sample.pose_gap_s)
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(row.to_csv())
        # one write() call per row keeps a torn row to the single line in flight
        self._poses.write(buffer.getvalue())
        self._poses.flush()
        if self.fsync:
            os.fsync(self._poses.fileno())
        self.next_index = index + 1
        self.samples_written += 1
        return row

    def update_manifest(self, **fields: Any) -> None:
        """Set top-level manifest keys (bounds, camera, map, ...) and rewrite it atomically."""
        self.manifest.update(fields)
        self._write_manifest()

    def close(self) -> None:
        if self._poses.closed:
            return
        try:
            self._poses.close()
            self.manifest["sessions"][-1]["samples"] = self.samples_written
            self.manifest["sessions"][-1]["ended"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            self._write_manifest()
        finally:
            self._lock.release()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
