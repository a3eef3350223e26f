"""Occupancy maps in ROS ``map_server`` format (DESIGN.md §4): a YAML file naming a PGM/PNG
image, its ``resolution`` (m/cell), ``origin`` ([x, y, yaw] of the lower-left pixel),
``occupied_thresh``, ``free_thresh`` and ``negate``.

Cells are classified the way map_server's *trinary* mode does: with ``p`` the pixel value,
``occ = p / 255`` if ``negate`` else ``(255 - p) / 255``; ``occ > occupied_thresh`` is
occupied, ``occ < free_thresh`` is free, anything between is unknown. Navigation treats
unknown like occupied (DESIGN.md §8.4): :meth:`OccupancyMap.is_free` is True only for known
free cells inside the map.

Row 0 of the image is the *top* of the map (largest y), as in map_server.

``m = OccupancyMap.load("config/maps/cabin.yaml"); m.inflate(0.4).is_free(1.0, 2.0)``
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from huskyloc.errors import InputError
from huskyloc.fileio import read_yaml_mapping

__all__ = ["FREE", "OCCUPIED", "UNKNOWN", "OccupancyMap", "classify_pixels"]

FREE = 0
OCCUPIED = 100
UNKNOWN = -1

_PIXEL_FREE = 254
_PIXEL_OCCUPIED = 0
_PIXEL_UNKNOWN = 205

Grid = npt.NDArray[np.int8]
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A 2-D grid of FREE / OCCUPIED / UNKNOWN cells placed in the map frame.

    ``grid[row, col]`` with row 0 at the top (largest y). ``origin`` is the map-frame pose
    (x_m, y_m, yaw_rad) of the lower-left corner of the lower-left cell.
    """

    grid: Grid
    resolution_m: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: str | None = None
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    _clearance: list[FloatArray] = field(default_factory=list, repr=False, compare=False)

    # -- loading and saving -------------------------------------------------------------------
    @classmethod
    def load(cls, yaml_path: str | Path) -> OccupancyMap:
        """Load a map_server YAML and its image; :class:`InputError` names the file and key."""
        path = Path(yaml_path)
        meta = read_yaml_mapping(path)
        image_name = _key(meta, "image", str, path)
        resolution = float(_key(meta, "resolution", (int, float), path))
        if not resolution > 0:
            raise InputError(f"{path}: resolution: must be > 0, got {resolution}")
        origin_raw = _key(meta, "origin", list, path)
        if len(origin_raw) != 3 or not all(isinstance(v, int | float) for v in origin_raw):
            raise InputError(f"{path}: origin: expected [x, y, yaw], got {origin_raw!r}")
        occupied = float(_key(meta, "occupied_thresh", (int, float), path, default=0.65))
        free = float(_key(meta, "free_thresh", (int, float), path, default=0.196))
        if not 0.0 <= free <= occupied <= 1.0:
            raise InputError(f"{path}: free_thresh/occupied_thresh: need 0 <= free <= occupied <= 1")
        negate = _key(meta, "negate", (bool, int), path, default=0)
        mode = _key(meta, "mode", str, path, default="trinary")
        if mode not in ("trinary", "scale"):
            raise InputError(f"{path}: mode: only 'trinary' and 'scale' are supported, got {mode!r}")
        image_path = (path.parent / image_name) if not Path(image_name).is_absolute() else Path(image_name)
        pixels = _read_image(image_path)
        grid = classify_pixels(pixels, negate=bool(negate), occupied_thresh=occupied, free_thresh=free)
        origin = (float(origin_raw[0]), float(origin_raw[1]), float(origin_raw[2]))
        return cls(grid=grid, resolution_m=resolution, origin=origin, source=str(path),
                   occupied_thresh=occupied, free_thresh=free)

    @classmethod
    def from_pixels(cls, pixels: npt.NDArray[np.uint8], resolution_m: float,
                    origin: tuple[float, float, float] = (0.0, 0.0, 0.0), *, negate: bool = False,
                    occupied_thresh: float = 0.65, free_thresh: float = 0.196,
                    source: str | None = None) -> OccupancyMap:
        """A map from map_server pixel values in memory (e.g. a sim world's ``occupancy()``:
        ``OccupancyMap.from_pixels(g.pixels, g.resolution_m, (*g.origin_xy, 0.0))``)."""
        grid = classify_pixels(pixels, negate=negate, occupied_thresh=occupied_thresh, free_thresh=free_thresh)
        return cls(grid=grid, resolution_m=float(resolution_m), origin=origin, source=source,
                   occupied_thresh=occupied_thresh, free_thresh=free_thresh)

    def save(self, yaml_path: str | Path, image_name: str | None = None) -> Path:
        """Write ``yaml_path`` and a PGM beside it (trinary, negate 0). Returns the YAML path."""
        import cv2

        path = Path(yaml_path)
        image_name = image_name or path.with_suffix(".pgm").name
        pixels = np.full(self.grid.shape, _PIXEL_UNKNOWN, dtype=np.uint8)
        pixels[self.grid == FREE] = _PIXEL_FREE
        pixels[self.grid == OCCUPIED] = _PIXEL_OCCUPIED
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path.parent / image_name), pixels):
            raise InputError(f"{path.parent / image_name}: cannot write image")
        meta = {"image": image_name, "mode": "trinary", "resolution": self.resolution_m,
                "origin": list(self.origin), "negate": 0,
                "occupied_thresh": self.occupied_thresh, "free_thresh": self.free_thresh}
        path.write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
        return path

    # -- geometry -----------------------------------------------------------------------------
    @property
    def height_cells(self) -> int:
        return int(self.grid.shape[0])

    @property
    def width_cells(self) -> int:
        return int(self.grid.shape[1])

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the map area in the map frame."""
        corners = np.array([[0.0, 0.0], [self.width_cells, 0.0], [0.0, self.height_cells],
                            [self.width_cells, self.height_cells]]) * self.resolution_m
        xs, ys = self._local_to_map(corners[:, 0], corners[:, 1])
        return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())

    def world_to_cell(self, x_m: Any, y_m: Any) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """(row, col) of the cells holding the points (arrays or scalars; may be outside)."""
        u, v = self._map_to_local(np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64))
        col = np.floor(u / self.resolution_m).astype(np.int64)
        row = self.height_cells - 1 - np.floor(v / self.resolution_m).astype(np.int64)
        return row, col

    def cell_to_world(self, row: Any, col: Any) -> tuple[FloatArray, FloatArray]:
        """Map-frame centre of cells (row, col)."""
        u = (np.asarray(col, dtype=np.float64) + 0.5) * self.resolution_m
        v = (self.height_cells - 1 - np.asarray(row, dtype=np.float64) + 0.5) * self.resolution_m
        return self._local_to_map(u, v)

    def _map_to_local(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = x - ox, y - oy
        return c * dx + s * dy, -s * dx + c * dy

    def _local_to_map(self, u: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        return ox + c * u - s * v, oy + s * u + c * v

    def in_bounds(self, x_m: float, y_m: float) -> bool:
        row, col = self.world_to_cell(x_m, y_m)
        return bool(0 <= row < self.height_cells and 0 <= col < self.width_cells)

    def value_at(self, x_m: Any, y_m: Any) -> npt.NDArray[np.int8]:
        """FREE/OCCUPIED/UNKNOWN at the points; outside the map reads UNKNOWN."""
        row, col = self.world_to_cell(x_m, y_m)
        inside = (row >= 0) & (row < self.height_cells) & (col >= 0) & (col < self.width_cells)
        out = np.full(np.shape(row), UNKNOWN, dtype=np.int8)
        out[inside] = self.grid[row[inside], col[inside]]
        return out

    def is_free(self, x_m: float, y_m: float) -> bool:
        """True only for a known-free cell inside the map (unknown and outside are not free)."""
        return bool(self.value_at(x_m, y_m) == FREE)

    def free_mask(self) -> npt.NDArray[np.bool_]:
        mask: npt.NDArray[np.bool_] = self.grid == FREE
        return mask

    def segment_free(self, x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> bool:
        """True when every cell the straight segment crosses is free (sampled at res/2)."""
        length_m = math.hypot(x1_m - x0_m, y1_m - y0_m)
        steps = max(2, math.ceil(length_m / (self.resolution_m / 2)) + 1)
        t = np.linspace(0.0, 1.0, steps)
        values = self.value_at(x0_m + t * (x1_m - x0_m), y0_m + t * (y1_m - y0_m))
        return bool(np.all(values == FREE))

    # -- clearance and inflation ----------------------------------------------------------------
    def clearance_grid(self) -> FloatArray:
        """Per cell: metres from its centre to the nearest non-free cell (occupied, unknown or
        off the map), measured to that cell's near edge; 0 for non-free cells."""
        if not self._clearance:
            import cv2

            padded = np.zeros((self.height_cells + 2, self.width_cells + 2), dtype=np.uint8)
            padded[1:-1, 1:-1] = self.free_mask().astype(np.uint8)
            dist_px = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
            clearance = np.clip(dist_px.astype(np.float64) - 0.5, 0.0, None) * self.resolution_m
            clearance[~self.free_mask()] = 0.0
            self._clearance.append(clearance)
        return self._clearance[0]

    def clearance_m(self, x_m: float, y_m: float) -> float:
        """Clearance at a point (0 outside the map or in a non-free cell)."""
        row, col = self.world_to_cell(x_m, y_m)
        if not (0 <= row < self.height_cells and 0 <= col < self.width_cells):
            return 0.0
        return float(self.clearance_grid()[row, col])

    def inflate(self, radius_m: float) -> OccupancyMap:
        """A copy where free cells closer than ``radius_m`` to any non-free cell (or to the map
        edge) become OCCUPIED. Unknown cells stay unknown."""
        if radius_m < 0:
            raise ValueError(f"radius_m must be >= 0, got {radius_m}")
        if radius_m == 0:
            return replace(self, grid=self.grid.copy(), _clearance=[])
        grid = self.grid.copy()
        grid[(grid == FREE) & (self.clearance_grid() < radius_m)] = OCCUPIED
        return replace(self, grid=grid, _clearance=[])

    # -- sampling -------------------------------------------------------------------------------
    def sample_free(self, rng: np.random.Generator, count: int) -> FloatArray:
        """``count`` points (N, 2) uniformly distributed over the free area."""
        rows, cols = np.nonzero(self.free_mask())
        if rows.size == 0:
            raise InputError(f"{self.source or 'map'}: has no free cells to sample")
        pick = rng.integers(0, rows.size, size=count)
        u = (cols[pick] + rng.random(count)) * self.resolution_m
        v = (self.height_cells - 1 - rows[pick] + rng.random(count)) * self.resolution_m
        x, y = self._local_to_map(u, v)
        return np.stack([x, y], axis=1)


def classify_pixels(pixels: npt.NDArray[np.uint8], *, negate: bool, occupied_thresh: float,
                    free_thresh: float) -> Grid:
    """map_server trinary classification of a grayscale image."""
    value = pixels.astype(np.float64) / 255.0
    occ = value if negate else 1.0 - value
    grid = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    grid[occ > occupied_thresh] = OCCUPIED
    grid[occ < free_thresh] = FREE
    return grid


_REQUIRED = object()


def _key(meta: dict[str, Any], key: str, kind: type | tuple[type, ...], path: Path,
         default: Any = _REQUIRED) -> Any:
    if key not in meta:
        if default is _REQUIRED:
            raise InputError(f"{path}: {key}: required key is missing")
        return default
    value = meta[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise InputError(f"{path}: {key}: unexpected value {value!r}")
    return value


def _read_image(path: Path) -> npt.NDArray[np.uint8]:
    import cv2

    if not path.is_file():
        raise InputError(f"{path}: map image not found")
    pixels = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if pixels is None:
        raise InputError(f"{path}: cannot decode map image")
    return np.asarray(pixels, dtype=np.uint8)
