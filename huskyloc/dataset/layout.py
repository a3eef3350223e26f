"""The on-disk format of a dataset (DESIGN.md §5): schema versions, ``poses.csv``'s columns,
one row and its text, and the names a sample's files take.

Schema 2 adds ``image_crc32`` to each row (the CRC-32 of the JPEG bytes written for it), so
``dataset check`` can tell a row's own image from another one under the same name. Schema 1
datasets (no such column) are read as before and stay schema 1 when continued.

Pure: no I/O. :mod:`huskyloc.dataset.reader` reads, :mod:`huskyloc.dataset.writer` writes and
:mod:`huskyloc.dataset.check` / :mod:`huskyloc.dataset.repairing` check and mend this format.
"""

from __future__ import annotations

import csv
import math
import re
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = [
    "INDEX_NAME",
    "ORPHANS_DIR",
    "POSES_COLUMNS",
    "POSES_COLUMNS_V1",
    "SCHEMA_VERSION",
    "SUPPORTED_SCHEMAS",
    "SampleRow",
    "TornRowError",
    "columns_of_header",
    "image_crc32",
    "parse_line",
]

SCHEMA_VERSION = 2
#: schema 1 (no per-row image checksum): still read, and continued in its own format
POSES_COLUMNS_V1 = ("index", "image", "t_unix_s", "t_mono_s", "x_m", "y_m", "yaw_rad", "mode",
                    "session", "pose_gap_s")
POSES_COLUMNS = (*POSES_COLUMNS_V1, "image_crc32")
SUPPORTED_SCHEMAS = {1: POSES_COLUMNS_V1, 2: POSES_COLUMNS}
#: any file name that holds (or held) sample NNNNNN: the image, its .tmp, a repair's orphan copy
INDEX_NAME = re.compile(r"^\.?(\d+)\.jpg")
#: where repair moves images no row refers to (never deleted)
ORPHANS_DIR = "orphans"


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
