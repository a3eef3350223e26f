"""Consistency check of a dataset directory (DESIGN.md §5).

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

Repairing what it finds is :mod:`huskyloc.dataset.repairing`. An unknown ``schema_version`` or a
foreign ``poses.csv`` header is reported as ``unrepairable``, not guessed at.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import yaml

from huskyloc.dataset.identity import jpeg_size, mixing_evidence
from huskyloc.dataset.layout import (
    POSES_COLUMNS,
    SUPPORTED_SCHEMAS,
    SampleRow,
    TornRowError,
    columns_of_header,
    image_crc32,
    parse_line,
)
from huskyloc.dataset.lock import LOCK_NAME, lock_held
from huskyloc.errors import InputError

__all__ = ["PROBLEM_KINDS", "CheckReport", "Problem", "check_dataset", "require_dataset", "session_rows"]

PROBLEM_KINDS = ("poses", "torn_row", "bad_row", "unsafe_path", "duplicate_index", "duplicate_image",
                 "missing_image", "corrupt_image", "image_mismatch", "orphan_image", "tmp_file", "manifest",
                 "mixed")
HEADER = ",".join(POSES_COLUMNS)
JPEG_SOI = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"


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


def session_rows(good: Iterable[tuple[int, SampleRow, str]]) -> dict[int, tuple[int, str]]:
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
    in_rows = session_rows(report.good)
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


def require_dataset(path: Path) -> None:
    """:class:`InputError` unless ``path`` is a dataset directory (has poses.csv or dataset.yaml)."""
    if not path.is_dir() or not ((path / "poses.csv").exists() or (path / "dataset.yaml").exists()):
        raise InputError(f"{path}: not a dataset (no poses.csv or dataset.yaml)")


def check_dataset(root: str | Path) -> CheckReport:
    """Inspect the dataset at ``root``; changes nothing. :class:`InputError` if ``root`` is
    not a dataset at all."""
    path = Path(root)
    require_dataset(path)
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
