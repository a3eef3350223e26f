"""What a dataset holds: counts, sessions, bounds and coverage (``huskyloc dataset info``).

Coverage, in percent:

- ``position``: with a map (``--map`` or the manifest's ``map``), the share of the map's free
  cells lying within ``radius_m`` (0.5 m) of some sample; without one, the share of
  ``cell_m`` (0.5 m) cells of a grid over the dataset bounds that hold a sample.
- ``yaw``: the share of 10° heading bins holding a sample.
- ``pose``: the share of (``cell_m`` cell, 45° heading sector) pairs holding a sample, over
  the cells that contain free map space (with a map) or over the whole grid (without): the
  figure the paper's real dataset was poor at near obstacles.

Only the good rows count (those :func:`~huskyloc.dataset.check.check_dataset` accepts), so
``info`` works on a dataset that still needs repair and says so.
"""

from __future__ import annotations

import itertools
import math
import statistics
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from huskyloc.dataset.check import CheckReport, check_dataset
from huskyloc.dataset.layout import ORPHANS_DIR, SampleRow
from huskyloc.errors import InputError

if TYPE_CHECKING:
    from huskyloc.occupancy import OccupancyMap

__all__ = ["Coverage", "DatasetInfo", "SessionInfo", "compute_coverage", "dataset_info", "load_map",
           "manifest_map_path", "summarise"]

RADIUS_M = 0.5
CELL_M = 0.5
YAW_BINS = 36
YAW_SECTORS = 8


@dataclass(frozen=True)
class Coverage:
    basis: str  # "map" or "grid"
    position_pct: float
    yaw_pct: float
    pose_pct: float
    radius_m: float = RADIUS_M
    cell_m: float = CELL_M
    yaw_bins: int = YAW_BINS
    yaw_sectors: int = YAW_SECTORS
    #: the denominator of ``position_pct``: free map cells, or grid cells
    cells: int = 0


@dataclass(frozen=True)
class SessionInfo:
    session: int
    mode: str
    samples: int
    started: str | None
    ended: str | None
    interrupted: bool
    duration_s: float
    rate_hz: float


@dataclass
class DatasetInfo:
    root: Path
    name: str
    created: str | None
    samples: int
    rows_total: int
    images: int
    orphans: int
    problems: dict[str, int]
    sessions: list[SessionInfo]
    modes: dict[str, int]
    bounds: tuple[float, float, float, float] | None
    camera: Any
    map_path: str | None
    coverage: Coverage | None
    pose_gap_max_s: float | None
    spacing_median_m: float | None
    repairs: int = 0
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["root"] = str(self.root)
        data["consistent"] = not self.problems
        return data

    def format_text(self) -> str:
        of_rows = f" (of {self.rows_total} rows)" if self.rows_total != self.samples else ""
        lines = [f"dataset {self.name} ({self.root})" + (f", created {self.created}" if self.created else ""),
                 f"  samples      {self.samples}{of_rows}",
                 f"  images       {self.images}" + (f" + {self.orphans} in {ORPHANS_DIR}/" if self.orphans else ""),
                 f"  modes        {', '.join(f'{m}: {n}' for m, n in self.modes.items()) or '-'}"]
        for s in self.sessions:
            state = " (interrupted)" if s.interrupted else ""
            lines.append(f"  session {s.session:<4} {s.mode:<12} {s.samples:>7} samples  {s.duration_s:8.1f} s  "
                         f"{s.rate_hz:6.2f} Hz  from {s.started or '?'}{state}")
        if self.bounds is not None:
            x0, y0, x1, y1 = self.bounds
            lines.append(f"  bounds       x {x0:.2f} .. {x1:.2f} m, y {y0:.2f} .. {y1:.2f} m "
                         f"({x1 - x0:.2f} x {y1 - y0:.2f} m)")
        if self.coverage is not None:
            c = self.coverage
            where = (f"free map cells within {c.radius_m:g} m of a sample" if c.basis == "map"
                     else f"{c.cell_m:g} m grid cells over the bounds holding a sample")
            lines += [f"  coverage     position {c.position_pct:.1f} % ({where}, of {c.cells})",
                      f"               yaw {c.yaw_pct:.1f} % of {c.yaw_bins} bins, "
                      f"pose {c.pose_pct:.1f} % of ({c.cell_m:g} m cell, {360 // c.yaw_sectors}° sector) pairs"]
        if self.spacing_median_m is not None:
            lines.append(f"  spacing      median {self.spacing_median_m:.3f} m between consecutive samples")
        if self.pose_gap_max_s is not None:
            lines.append(f"  pose gap     max {self.pose_gap_max_s:.3f} s")
        if self.map_path:
            lines.append(f"  map          {self.map_path}")
        if self.repairs:
            lines.append(f"  repairs      {self.repairs} (see dataset.yaml)")
        lines += [f"  note         {n}" for n in self.notes]
        lines.append("  check        " + ("consistent" if not self.problems else
                                         ", ".join(f"{k}: {v}" for k, v in self.problems.items())
                                         + " (run `huskyloc dataset check --repair`)"))
        return "\n".join(lines)


def manifest_map_path(root: Path, manifest: dict[str, Any] | None) -> Path | None:
    """The map_server YAML the manifest names: ``map: PATH`` or ``map: {yaml: PATH}``
    (``path``/``file`` also accepted), absolute or relative to the dataset directory."""
    value = (manifest or {}).get("map")
    if isinstance(value, dict):
        value = value.get("yaml") or value.get("path") or value.get("file")
    if not isinstance(value, str) or not value:
        return None
    path = Path(value)
    if not path.is_absolute():
        inside = root / path
        path = inside if inside.exists() else path
    return path


def load_map(path: Path) -> OccupancyMap:
    from huskyloc.occupancy import OccupancyMap

    return OccupancyMap.load(path)


def _yaw_index(yaw_rad: npt.NDArray[np.float64], bins: int) -> npt.NDArray[np.int64]:
    fraction = np.mod(yaw_rad + math.pi, 2.0 * math.pi) / (2.0 * math.pi)
    return np.minimum((fraction * bins).astype(np.int64), bins - 1)


def _map_coverage(poses: npt.NDArray[np.float64], occupancy: OccupancyMap) -> tuple[float, float, int]:
    """(position %, pose %, free cells) against a map."""
    import cv2

    free = occupancy.free_mask()
    free_cells = int(free.sum())
    if free_cells == 0:
        return 0.0, 0.0, 0
    rows, cols = occupancy.world_to_cell(poses[:, 0], poses[:, 1])
    inside = (rows >= 0) & (rows < occupancy.height_cells) & (cols >= 0) & (cols < occupancy.width_cells)
    not_sample = np.full(free.shape, 255, dtype=np.uint8)
    not_sample[rows[inside], cols[inside]] = 0
    if not inside.any():
        position = 0.0
    else:
        distance_px = cv2.distanceTransform(not_sample, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        position = 100.0 * float((free & (distance_px * occupancy.resolution_m <= RADIUS_M)).sum()) / free_cells
    # coarse cells holding free space, on a grid over the map's bounds
    x0, y0, x1, y1 = occupancy.bounds()
    nx, ny = max(1, math.ceil((x1 - x0) / CELL_M)), max(1, math.ceil((y1 - y0) / CELL_M))
    fr, fc = np.nonzero(free)
    fx, fy = occupancy.cell_to_world(fr, fc)
    reachable = np.zeros((ny, nx), dtype=bool)
    reachable[_coarse(fy, y0, ny), _coarse(fx, x0, nx)] = True
    covered = np.zeros((ny, nx, YAW_SECTORS), dtype=bool)
    covered[_coarse(poses[:, 1], y0, ny), _coarse(poses[:, 0], x0, nx), _yaw_index(poses[:, 2], YAW_SECTORS)] = True
    pose = 100.0 * float((covered & reachable[:, :, None]).sum()) / (int(reachable.sum()) * YAW_SECTORS)
    return position, pose, free_cells


def _coarse(values: npt.NDArray[np.float64], start: float, count: int) -> npt.NDArray[np.int64]:
    return np.clip(np.floor((values - start) / CELL_M).astype(np.int64), 0, count - 1)


def compute_coverage(poses: npt.NDArray[np.float64], *, occupancy: OccupancyMap | None = None,
                     bounds: tuple[float, float, float, float] | None = None) -> Coverage:
    """Coverage of ``poses`` (N, 3: x_m, y_m, yaw_rad); see the module docstring."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    yaw_pct = 100.0 * len(np.unique(_yaw_index(poses[:, 2], YAW_BINS))) / YAW_BINS if len(poses) else 0.0
    if occupancy is not None:
        position, pose, cells = _map_coverage(poses, occupancy)
        return Coverage("map", position, yaw_pct, pose, cells=cells)
    if bounds is None:
        if not len(poses):
            return Coverage("grid", 0.0, 0.0, 0.0)
        bounds = (float(poses[:, 0].min()), float(poses[:, 1].min()),
                  float(poses[:, 0].max()), float(poses[:, 1].max()))
    x0, y0, x1, y1 = bounds
    nx, ny = max(1, math.ceil((x1 - x0) / CELL_M)), max(1, math.ceil((y1 - y0) / CELL_M))
    inside = (poses[:, 0] >= x0) & (poses[:, 0] <= x1) & (poses[:, 1] >= y0) & (poses[:, 1] <= y1)
    kept = poses[inside]
    ix, iy = _coarse(kept[:, 0], x0, nx), _coarse(kept[:, 1], y0, ny)
    position = 100.0 * len(set(zip(ix.tolist(), iy.tolist(), strict=True))) / (nx * ny)
    sectors = _yaw_index(kept[:, 2], YAW_SECTORS)
    pose = 100.0 * len(set(zip(ix.tolist(), iy.tolist(), sectors.tolist(), strict=True))) / (nx * ny * YAW_SECTORS)
    return Coverage("grid", position, yaw_pct, pose, cells=nx * ny)


def _sessions(rows: list[SampleRow], manifest: dict[str, Any] | None) -> list[SessionInfo]:
    entries = {int(s["session"]): s for s in (manifest or {}).get("sessions") or []
               if isinstance(s, dict) and isinstance(s.get("session"), int)}
    by_session: dict[int, list[SampleRow]] = {}
    for row in rows:
        by_session.setdefault(row.session, []).append(row)
    out = []
    for session in sorted(set(entries) | set(by_session)):
        entry, members = entries.get(session, {}), by_session.get(session, [])
        times = [r.t_unix_s for r in members]
        duration_s = (max(times) - min(times)) if times else 0.0
        out.append(SessionInfo(
            session=session, mode=str(entry.get("mode") or (members[0].mode if members else "?")),
            samples=len(members), started=_text(entry.get("started")), ended=_text(entry.get("ended")),
            interrupted=bool(entry.get("interrupted")) or (bool(entry) and "ended" not in entry),
            duration_s=duration_s, rate_hz=(len(members) - 1) / duration_s if duration_s > 0 else 0.0))
    return out


def _text(value: Any) -> str | None:
    return None if value is None else str(value)


def _spacing_median_m(rows: list[SampleRow]) -> float | None:
    steps = [math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(rows)
             if a.session == b.session]
    return statistics.median(steps) if steps else None


def dataset_info(root: str | Path, *, map_path: str | Path | None = None) -> DatasetInfo:
    """Summarise the dataset at ``root`` (read-only)."""
    return summarise(check_dataset(Path(root)), map_path=map_path)


def summarise(report: CheckReport, *, map_path: str | Path | None = None) -> DatasetInfo:
    """:func:`dataset_info` from an existing check report."""
    path = report.root
    rows = [row for _, row, _ in report.good]
    manifest = report.manifest
    notes: list[str] = []
    poses = np.array([[r.x_m, r.y_m, r.yaw_rad] for r in rows], dtype=np.float64).reshape(-1, 3)
    bounds = None
    if len(poses):
        bounds = (float(poses[:, 0].min()), float(poses[:, 1].min()),
                  float(poses[:, 0].max()), float(poses[:, 1].max()))
    chosen_map = Path(map_path) if map_path is not None else manifest_map_path(path, manifest)
    occupancy = None
    if chosen_map is not None:
        try:
            occupancy = load_map(chosen_map)
        except InputError as exc:
            if map_path is not None:
                raise
            notes.append(f"map named in dataset.yaml not used: {exc}")
            chosen_map = None
    manifest_bounds = (manifest or {}).get("bounds")
    grid_bounds = None
    if isinstance(manifest_bounds, dict) and {"x_min", "y_min", "x_max", "y_max"} <= set(manifest_bounds):
        grid_bounds = (float(manifest_bounds["x_min"]), float(manifest_bounds["y_min"]),
                       float(manifest_bounds["x_max"]), float(manifest_bounds["y_max"]))
    coverage = compute_coverage(poses, occupancy=occupancy, bounds=grid_bounds) if len(poses) else None
    orphans_dir = path / ORPHANS_DIR
    orphans = sum(1 for p in orphans_dir.iterdir() if p.suffix == ".jpg" or ".jpg." in p.name) \
        if orphans_dir.is_dir() else 0
    modes: dict[str, int] = {}
    for row in rows:
        modes[row.mode] = modes.get(row.mode, 0) + 1
    repairs = (manifest or {}).get("repairs")
    return DatasetInfo(
        root=path, name=str((manifest or {}).get("name") or path.resolve().name),
        created=_text((manifest or {}).get("created")), samples=len(rows), rows_total=report.rows_total,
        images=report.images, orphans=orphans, problems=report.counts(), sessions=_sessions(rows, manifest),
        modes=modes, bounds=bounds, camera=(manifest or {}).get("camera"),
        map_path=str(chosen_map) if chosen_map is not None else None, coverage=coverage,
        pose_gap_max_s=max((r.pose_gap_s for r in rows), default=None),
        spacing_median_m=_spacing_median_m(rows), repairs=len(repairs) if isinstance(repairs, list) else 0,
        notes=notes)
