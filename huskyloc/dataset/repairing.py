"""Repair of a dataset directory (DESIGN.md §5): what :func:`~huskyloc.dataset.check.check_dataset`
found, mended without losing a good sample.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from huskyloc.dataset.check import CheckReport, Problem, check_dataset, require_dataset, session_rows
from huskyloc.dataset.layout import ORPHANS_DIR, SUPPORTED_SCHEMAS
from huskyloc.dataset.lock import LOCK_WAIT_S, DatasetLock
from huskyloc.errors import InputError
from huskyloc.fileio import atomic_write_text, fsync_dir

__all__ = ["ROW_DROPPING_KINDS", "RepairResult", "repair"]

DROPPED_ROWS_FILE = "dropped-rows.csv"
REPAIR_DETAIL_LIMIT = 50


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
    rows = session_rows(report.good)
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

    Raises :class:`~huskyloc.dataset.lock.DatasetBusyError` while a writer holds the lock,
    and :class:`InputError` for a dataset it must not guess about.
    """
    path = Path(root)
    require_dataset(path)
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
