"""Consistency check and repair of a dataset directory (DESIGN.md §5).

:func:`check_dataset` reads without changing anything and lists every problem:

==================  ==========================================================================
``torn_row``        a row cut short (no newline, wrong field count, NUL tail after a power cut)
``bad_row``         a complete line that does not parse (a bad number, an empty line)
``unsafe_path``     a row whose image path leaves the dataset directory
``duplicate_index`` a second row with an index already used
``duplicate_image`` a second row naming an image another row already uses
``missing_image``   a row whose image file does not exist
``corrupt_image``   a row whose image is empty or not a JPEG
``image_mismatch``  a row whose image is not the one written for it (its ``image_crc32`` differs)
``orphan_image``    an image in ``images/`` that no good row refers to
``tmp_file``        a leftover ``*.tmp`` (an image or manifest write that never finished)
``manifest``        ``dataset.yaml`` missing, unreadable, or out of step with ``poses.csv``
``poses``           ``poses.csv`` missing or with a header that is not ours
``mixed``           samples of several places, image sizes or pose frames in one dataset
==================  ==========================================================================

:func:`repair` (under the writer lock) keeps every good row byte for byte, and:

- rewrites ``poses.csv`` atomically without the torn/bad rows and the rows whose image is
  missing, corrupt, already used or not the one written for the row; the dropped lines are appended to
  ``orphans/dropped-rows.csv``, not thrown away;
- moves images no good row refers to into ``orphans/`` — never deletes an image. A row is
  never invented for an orphan: its pose exists nowhere but in the lost row;
- removes ``*.tmp`` files (by construction never a complete sample: the rename did not happen);
- rebuilds the sessions' sample counts in ``dataset.yaml`` (a killed writer never wrote them),
  recreates a missing or unreadable manifest from the rows, the images (camera size) and
  ``map/`` (the unreadable one is kept beside it), and appends a ``repairs`` entry.

A ``mixed`` dataset is reported, not repaired: which samples belong is not for a tool to guess.

Each step is atomic or idempotent, so a repair interrupted by a crash is finished by running
it again. An unknown ``schema_version`` or a foreign ``poses.csv`` header is not guessed at:
:class:`InputError`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import yaml

from huskyloc.dataset.identity import jpeg_size, mixing_evidence
from huskyloc.dataset.lock import LOCK_NAME, LOCK_WAIT_S, DatasetLock, lock_held
from huskyloc.dataset.store import (
    ORPHANS_DIR,
    POSES_COLUMNS,
    SUPPORTED_SCHEMAS,
    SampleRow,
    TornRowError,
    columns_of_header,
    image_crc32,
    parse_line,
)
from huskyloc.errors import InputError
from huskyloc.fileio import atomic_write_text, fsync_dir

__all__ = ["PROBLEM_KINDS", "CheckReport", "Problem", "RepairResult", "check_dataset", "repair"]

PROBLEM_KINDS = ("poses", "torn_row", "bad_row", "unsafe_path", "duplicate_index", "duplicate_image",
                 "missing_image", "corrupt_image", "image_mismatch", "orphan_image", "tmp_file", "manifest",
                 "mixed")
HEADER = ",".join(POSES_COLUMNS)
JPEG_SOI = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"
DROPPED_ROWS_FILE = "dropped-rows.csv"
REPAIR_DETAIL_LIMIT = 50


@dataclass(frozen=True, slots=True)
class Problem:
    kind: str
    detail: str
    line: int | None = None
    path: str | None = None  # relative to the dataset root

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "line": self.line, "path": self.path, "detail": self.detail}

    def __str__(self) -> str:
        where = ", ".join(w for w in (f"line {self.line}" if self.line else "", self.path or "") if w)
        return f"{where}: {self.detail}" if where else self.detail


@dataclass
class CheckReport:
    """What :func:`check_dataset` found. ``consistent`` when there is no problem at all."""

    root: Path
    rows_total: int = 0
    rows_good: int = 0
    images: int = 0
    writer_active: bool = False
    problems: list[Problem] = field(default_factory=list)
    #: the good rows, (line number, row, raw line), in file order
    good: list[tuple[int, SampleRow, str]] = field(default_factory=list, repr=False)
    #: manifest as read (None when missing or unreadable)
    manifest: dict[str, Any] | None = field(default=None, repr=False)
    #: a reason repair must not touch this dataset (unknown schema, foreign header)
    unrepairable: str | None = None
    #: poses.csv's columns (schema 1 or 2)
    columns: tuple[str, ...] = POSES_COLUMNS
    #: (width, height) of each good row's image, by line number (where the JPEG says)
    image_sizes: dict[int, tuple[int, int]] = field(default_factory=dict, repr=False)

    @property
    def consistent(self) -> bool:
        return not self.problems

    def count(self, kind: str) -> int:
        return sum(1 for p in self.problems if p.kind == kind)

    def counts(self) -> dict[str, int]:
        return {kind: n for kind in PROBLEM_KINDS if (n := self.count(kind))}

    def to_dict(self) -> dict[str, Any]:
        return {"dataset": str(self.root), "consistent": self.consistent,
                "writer_active": self.writer_active, "rows": self.rows_total,
                "good_rows": self.rows_good, "images": self.images, "counts": self.counts(),
                "unrepairable": self.unrepairable,
                "problems": [p.to_dict() for p in self.problems]}

    def format_text(self, *, limit_per_kind: int = 20) -> str:
        lines = [f"dataset {self.root}: {self.rows_total} rows, {self.rows_good} good, "
                 f"{self.images} images"]
        if self.writer_active:
            lines.append("  note: a writer holds the dataset lock; the sample in flight may show up below")
        for kind, total in self.counts().items():
            shown = [p for p in self.problems if p.kind == kind][:limit_per_kind]
            lines += [f"  {kind:<16} {p}" for p in shown]
            if total > len(shown):
                lines.append(f"  {kind:<16} ... and {total - len(shown)} more")
        if self.consistent:
            lines.append("consistent")
        elif self.count("mixed") == len(self.problems):
            lines.append(f"{len(self.problems)} problem(s): the dataset mixes samples that do not belong together; "
                         "repair cannot unmix it (copy the sessions you want into new datasets)")
        elif self.unrepairable:
            lines.append(f"{len(self.problems)} problem(s); cannot repair: {self.unrepairable}")
        else:
            lines.append(f"{len(self.problems)} problem(s); `huskyloc dataset check {self.root} --repair` "
                         "fixes them and keeps every good sample")
        return "\n".join(lines)


# -- checking ------------------------------------------------------------------------------
def _image_problem(data: bytes) -> str | None:
    """Why the bytes are not a usable JPEG (None when they are): the writer fsyncs before
    renaming, so a damaged image means a damaged disk, not a crash."""
    if len(data) < 4:
        return f"{len(data)} bytes"
    if data[:2] != JPEG_SOI:
        return "not a JPEG (no start-of-image marker)"
    if JPEG_EOI not in data[-64:]:
        return "truncated JPEG (no end-of-image marker)"
    return None


def _safe_relative(image: str) -> bool:
    pure = PurePosixPath(image)
    return bool(image) and not pure.is_absolute() and ".." not in pure.parts and "\\" not in image


def _check_rows(root: Path, report: CheckReport, lines: list[str]) -> None:
    seen_index: dict[int, int] = {}
    seen_image: dict[str, int] = {}
    for number, line in enumerate(lines[1:], start=2):
        report.rows_total += 1
        try:
            row = parse_line(line, report.columns)
        except TornRowError as exc:
            report.problems.append(Problem("torn_row", str(exc), line=number))
            continue
        except ValueError as exc:
            report.problems.append(Problem("bad_row", f"does not parse: {exc}", line=number))
            continue
        if not _safe_relative(row.image):
            report.problems.append(Problem("unsafe_path", "image path leaves the dataset", number, row.image))
            continue
        if row.index in seen_index:
            report.problems.append(Problem("duplicate_index", f"index {row.index} already on line "
                                           f"{seen_index[row.index]}", number, row.image))
            continue
        if row.image in seen_image:
            report.problems.append(Problem("duplicate_image", f"image already used on line "
                                           f"{seen_image[row.image]}", number, row.image))
            continue
        image_path = root / row.image
        if not image_path.is_file():
            report.problems.append(Problem("missing_image", f"row {row.index}: image file missing",
                                           number, row.image))
            continue
        try:
            data = image_path.read_bytes()
        except OSError as exc:
            report.problems.append(Problem("corrupt_image", f"row {row.index}: unreadable: {exc.strerror or exc}",
                                           number, row.image))
            continue
        why = _image_problem(data)
        if why is not None:
            report.problems.append(Problem("corrupt_image", f"row {row.index}: {why}", number, row.image))
            continue
        if row.image_crc32 is not None and image_crc32(data) != row.image_crc32:
            report.problems.append(Problem("image_mismatch", f"row {row.index}: the image is not the one written "
                                           f"for this row (crc32 {image_crc32(data)}, row says {row.image_crc32})",
                                           number, row.image))
            continue
        size = jpeg_size(data)
        if size is not None:
            report.image_sizes[number] = size
        seen_index[row.index] = number
        seen_image[row.image] = number
        report.good.append((number, row, line))
    report.rows_good = len(report.good)


def _check_files(root: Path, report: CheckReport) -> None:
    referenced = {PurePosixPath(row.image).as_posix() for _, row, _ in report.good}
    images_dir = root / "images"
    entries = sorted(os.scandir(images_dir), key=lambda e: e.name) if images_dir.is_dir() else []
    for entry in entries:
        relative = f"images/{entry.name}"
        if entry.name.endswith(".tmp"):
            report.problems.append(Problem("tmp_file", "unfinished write", path=relative))
        elif entry.name.startswith(".") or not entry.is_file():
            continue
        else:
            report.images += 1
            if relative not in referenced:
                report.problems.append(Problem("orphan_image", "no good row refers to it", path=relative))
    for entry in sorted(os.scandir(root), key=lambda e: e.name):
        if entry.name.endswith(".tmp") and entry.is_file():
            report.problems.append(Problem("tmp_file", "unfinished write", path=entry.name))


def _session_rows(good: Iterable[tuple[int, SampleRow, str]]) -> dict[int, tuple[int, str]]:
    """session -> (rows, mode of its first row)."""
    sessions: dict[int, tuple[int, str]] = {}
    for _, row, _ in good:
        count, mode = sessions.get(row.session, (0, row.mode))
        sessions[row.session] = (count + 1, mode)
    return sessions


def _check_manifest(root: Path, report: CheckReport) -> None:
    path = root / "dataset.yaml"
    if not path.exists():
        report.problems.append(Problem("manifest", "dataset.yaml is missing", path="dataset.yaml"))
        return
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        report.problems.append(Problem("manifest", f"unreadable: {exc}", path="dataset.yaml"))
        return
    if not isinstance(data, dict):
        report.problems.append(Problem("manifest", "top level is not a mapping", path="dataset.yaml"))
        return
    report.manifest = data
    version = data.get("schema_version")
    readable = sorted(SUPPORTED_SCHEMAS)
    if version not in SUPPORTED_SCHEMAS:
        report.problems.append(Problem("manifest", f"schema_version {version!r}, this huskyloc reads "
                                       f"{' and '.join(map(str, readable))}", path="dataset.yaml"))
        report.unrepairable = f"dataset.yaml: schema_version {version!r} is not one of {readable}"
        return
    sessions = data.get("sessions")
    if not isinstance(sessions, list) or not all(isinstance(s, dict) and isinstance(s.get("session"), int)
                                                 for s in sessions):
        report.problems.append(Problem("manifest", "sessions: expected a list of {session: N, ...}",
                                       path="dataset.yaml"))
        return
    recorded = {int(s["session"]): s for s in sessions}
    in_rows = _session_rows(report.good)
    for session, (rows, _mode) in sorted(in_rows.items()):
        entry = recorded.get(session)
        if entry is None:
            report.problems.append(Problem("manifest", f"session {session} has {rows} rows but no "
                                           "entry in sessions", path="dataset.yaml"))
        elif entry.get("samples") != rows:
            report.problems.append(Problem("manifest", f"session {session} records {entry.get('samples')!r} "
                                           f"samples, poses.csv has {rows}", path="dataset.yaml"))
    for session, entry in sorted(recorded.items()):
        if session not in in_rows and entry.get("samples") not in (0, None):
            report.problems.append(Problem("manifest", f"session {session} records {entry.get('samples')!r} "
                                           "samples, poses.csv has 0", path="dataset.yaml"))


def _check_mixed(root: Path, report: CheckReport) -> None:
    rows_by_line = {number: row for number, row, _ in report.good}
    sizes = {rows_by_line[number].index: size for number, size in report.image_sizes.items()}
    for path, detail in mixing_evidence(root, report.manifest, sizes):
        report.problems.append(Problem("mixed", detail, path=path))


def _require_dataset(path: Path) -> None:
    if not path.is_dir() or not ((path / "poses.csv").exists() or (path / "dataset.yaml").exists()):
        raise InputError(f"{path}: not a dataset (no poses.csv or dataset.yaml)")


def check_dataset(root: str | Path) -> CheckReport:
    """Inspect the dataset at ``root``; changes nothing. :class:`InputError` if ``root`` is
    not a dataset at all."""
    path = Path(root)
    _require_dataset(path)
    poses = path / "poses.csv"
    report = CheckReport(root=path, writer_active=lock_held(path) if (path / LOCK_NAME).exists() else False)
    lines: list[str] = []
    if not poses.exists():
        report.problems.append(Problem("poses", "poses.csv is missing", path="poses.csv"))
    else:
        try:
            lines = poses.read_text(encoding="utf-8", errors="replace").splitlines(keepends=True)
        except OSError as exc:
            raise InputError(f"{poses}: cannot read: {exc.strerror or exc}") from exc
        columns = columns_of_header(lines[0]) if lines else None
        if not lines:
            report.problems.append(Problem("poses", "poses.csv is empty (no header)", path="poses.csv"))
        elif columns is None:
            report.problems.append(Problem("poses", f"line 1 is not the header {HEADER}", line=1,
                                           path="poses.csv"))
            report.unrepairable = "poses.csv: unknown header"
            lines = []
        else:
            report.columns = columns
    if lines:
        _check_rows(path, report, lines)
    _check_files(path, report)
    _check_manifest(path, report)
    _check_mixed(path, report)
    return report


# -- repairing -----------------------------------------------------------------------------
@dataclass
class RepairResult:
    before: CheckReport
    after: CheckReport
    dropped_rows: list[Problem] = field(default_factory=list)
    moved_images: list[str] = field(default_factory=list)
    removed_tmp: list[str] = field(default_factory=list)
    manifest_rebuilt: bool = False
    #: nothing repair may touch was wrong (only a ``mixed`` dataset, which it reports)
    untouched: bool = False

    @property
    def changed(self) -> bool:
        return not self.before.consistent and not self.untouched

    def to_dict(self) -> dict[str, Any]:
        return {"changed": self.changed, "dropped_rows": [p.to_dict() for p in self.dropped_rows],
                "moved_to_orphans": self.moved_images, "removed_tmp": self.removed_tmp,
                "manifest_rebuilt": self.manifest_rebuilt}

    def format_text(self) -> str:
        if not self.changed:
            return "nothing to repair"
        return (f"repaired: dropped {len(self.dropped_rows)} row(s), moved {len(self.moved_images)} "
                f"image(s) to {ORPHANS_DIR}/, removed {len(self.removed_tmp)} tmp file(s)"
                + (", rebuilt dataset.yaml" if self.manifest_rebuilt else "")
                + f"; {self.after.rows_good} good samples kept")


def _free_name(folder: Path, name: str) -> Path:
    target = folder / name
    n = 1
    while target.exists():
        target = folder / f"{name}.{n}"
        n += 1
    return target


def _rewrite_poses(root: Path, report: CheckReport, dropped: list[Problem], lines_by_number: dict[int, str]) -> None:
    orphans = root / ORPHANS_DIR
    if dropped:
        orphans.mkdir(exist_ok=True)
        with open(orphans / DROPPED_ROWS_FILE, "a", encoding="utf-8", newline="") as handle:
            for problem in dropped:
                raw = lines_by_number.get(problem.line or 0, "").rstrip("\r\n").replace("\x00", "")
                handle.write(f"# {problem.kind}: {problem.detail}\n{raw}\n")
            handle.flush()
            os.fsync(handle.fileno())
    header = ",".join(report.columns)
    atomic_write_text(root / "poses.csv", header + "\n" + "".join(line for _, _, line in report.good))


def _move_orphans(root: Path, report: CheckReport) -> list[str]:
    moved: list[str] = []
    # orphans are judged against the good rows, so this includes the images of dropped rows
    orphan_paths = [p.path for p in report.problems if p.kind == "orphan_image" and p.path]
    if not orphan_paths:
        return moved
    folder = root / ORPHANS_DIR
    folder.mkdir(exist_ok=True)
    for relative in orphan_paths:
        source = root / relative
        if not source.is_file():
            continue
        target = _free_name(folder, source.name)
        os.replace(source, target)
        moved.append(f"{relative} -> {target.relative_to(root).as_posix()}")
    fsync_dir(folder)
    fsync_dir(root / "images")
    return moved


def _remove_tmp(root: Path, report: CheckReport) -> list[str]:
    removed = []
    for problem in report.problems:
        if problem.kind == "tmp_file" and problem.path:
            (root / problem.path).unlink(missing_ok=True)
            removed.append(problem.path)
    return removed


def _recovered_identity(root: Path, report: CheckReport) -> dict[str, Any]:
    """What a lost manifest said that the files still show: the camera size (the images) and
    the map (the only one under ``map/``), so a later capture can still be checked against it."""
    fields: dict[str, Any] = {}
    sizes = set(report.image_sizes.values())
    if len(sizes) == 1:
        width, height = sizes.pop()
        fields["camera"] = {"width": width, "height": height}
    maps = sorted((root / "map").glob("*.yaml")) if (root / "map").is_dir() else []
    if len(maps) == 1:
        fields["map"] = maps[0].relative_to(root).as_posix()
    return fields


def _rebuild_manifest(root: Path, report: CheckReport, result: RepairResult) -> None:
    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    manifest = report.manifest
    if manifest is None:
        path = root / "dataset.yaml"
        if path.exists():  # unreadable: keep it for a human, beside the rebuilt one
            os.replace(path, _free_name(root, f"dataset.yaml.unreadable-{now.replace(':', '')}"))
        manifest = {"schema_version": next(v for v, c in SUPPORTED_SCHEMAS.items() if c == report.columns),
                    "name": root.resolve().name, "created": now, "sessions": [], "rebuilt_by_repair": now}
        manifest.update(_recovered_identity(root, report))
        result.manifest_rebuilt = True
    sessions = manifest.get("sessions")
    if not isinstance(sessions, list):
        sessions = []
    entries = [s for s in sessions if isinstance(s, dict) and isinstance(s.get("session"), int)]
    by_session = {int(s["session"]): s for s in entries}
    rows = _session_rows(report.good)
    for session, (count, mode) in sorted(rows.items()):
        if session not in by_session:
            by_session[session] = {"session": session, "mode": mode, "reconstructed": True}
        by_session[session]["samples"] = count
    for session, entry in by_session.items():
        if session not in rows:
            entry["samples"] = 0
        if "ended" not in entry:  # we hold the lock, so its writer died without closing
            entry["interrupted"] = True
    manifest["sessions"] = [by_session[k] for k in sorted(by_session)]

    def summary(items: list[str]) -> list[str]:
        return items[:REPAIR_DETAIL_LIMIT] + ([f"... and {len(items) - REPAIR_DETAIL_LIMIT} more"]
                                              if len(items) > REPAIR_DETAIL_LIMIT else [])
    previous = manifest.get("repairs")
    repairs: list[Any] = previous if isinstance(previous, list) else []
    repairs.append({"at": now, "problems": report.counts(), "good_rows_kept": report.rows_good,
                    "dropped_rows": summary([f"line {p.line}: {p.kind}: {p.detail}" for p in result.dropped_rows]),
                    "moved_to_orphans": summary(result.moved_images),
                    "removed_tmp": summary(result.removed_tmp)})
    manifest["repairs"] = repairs
    atomic_write_text(root / "dataset.yaml", yaml.safe_dump(manifest, sort_keys=False))


ROW_DROPPING_KINDS = ("torn_row", "bad_row", "unsafe_path", "duplicate_index", "duplicate_image",
                      "missing_image", "corrupt_image", "image_mismatch")


def repair(root: str | Path) -> RepairResult:
    """Make the dataset consistent without losing a good sample (see the module docstring).

    Raises :class:`~huskyloc.dataset.store.DatasetBusyError` while a writer holds the lock,
    and :class:`InputError` for a dataset it must not guess about.
    """
    path = Path(root)
    _require_dataset(path)
    lock = DatasetLock(path)
    lock.acquire(wait_s=LOCK_WAIT_S)
    try:
        before = check_dataset(path)
        before.writer_active = False  # the lock it saw held is ours
        if before.consistent:
            return RepairResult(before=before, after=before)
        if before.unrepairable:
            raise InputError(f"{path}: not repaired: {before.unrepairable}")
        if before.count("mixed") == len(before.problems):
            return RepairResult(before=before, after=before, untouched=True)
        result = RepairResult(before=before, after=before)
        result.dropped_rows = [p for p in before.problems if p.kind in ROW_DROPPING_KINDS]
        poses_text = (path / "poses.csv").read_text(encoding="utf-8", errors="replace") \
            if (path / "poses.csv").exists() else ""
        lines_by_number = dict(enumerate(poses_text.splitlines(keepends=True), start=1))
        if result.dropped_rows or before.count("poses"):
            _rewrite_poses(path, before, result.dropped_rows, lines_by_number)
        result.moved_images = _move_orphans(path, before)
        result.removed_tmp = _remove_tmp(path, before)
        _rebuild_manifest(path, before, result)
        result.after = check_dataset(path)
        result.after.writer_active = False
    finally:
        lock.release()
    return result
