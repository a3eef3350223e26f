"""Reading a dataset directory: its manifest, its rows, and :class:`Dataset`, the loaded whole
that training, evaluation and replay use.

A torn last row (a crash mid-append) is skipped; anything else that is wrong raises
:class:`~huskyloc.errors.InputError` naming the file and line. The format itself is in
:mod:`huskyloc.dataset.layout`.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from huskyloc.dataset.layout import (
    POSES_COLUMNS,
    SUPPORTED_SCHEMAS,
    SampleRow,
    TornRowError,
    columns_of_header,
    parse_line,
)
from huskyloc.errors import InputError
from huskyloc.fileio import read_yaml_mapping

__all__ = ["Dataset", "iter_rows", "read_dataset", "read_manifest"]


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
