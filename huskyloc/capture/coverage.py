"""Sample coverage over (x, y, yaw) cells of the reachable map area: the status line's
coverage figure and the score the coverage-seeking walker minimises."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from drivers.geometry import Pose2D
from huskyloc.occupancy import OccupancyMap

__all__ = ["CoverageGrid"]


class CoverageGrid:
    """Sample counts per (x cell, y cell, yaw bin). A cell is *reachable* when any free cell of
    the inflated map lies in it; coverage = reachable (x, y, yaw) cells with a sample / all."""

    def __init__(self, free_map: OccupancyMap, cell_m: float, yaw_bins: int):
        self.cell_m = cell_m
        self.yaw_bins = yaw_bins
        x_min, y_min, x_max, y_max = free_map.bounds()
        self.x_min_m, self.y_min_m = x_min, y_min
        self.nx = max(1, math.ceil((x_max - x_min) / cell_m))
        self.ny = max(1, math.ceil((y_max - y_min) / cell_m))
        self.counts: npt.NDArray[np.int32] = np.zeros((self.ny, self.nx, yaw_bins), dtype=np.int32)
        self.reachable: npt.NDArray[np.bool_] = np.zeros((self.ny, self.nx), dtype=np.bool_)
        rows, cols = np.nonzero(free_map.free_mask())
        if rows.size:
            xs, ys = free_map.cell_to_world(rows, cols)
            ix, iy = self._xy_index(xs, ys)
            self.reachable[iy, ix] = True
        self.samples = 0

    def _xy_index(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        ix = np.floor((np.asarray(x_m, dtype=np.float64) - self.x_min_m) / self.cell_m).astype(np.int64)
        iy = np.floor((np.asarray(y_m, dtype=np.float64) - self.y_min_m) / self.cell_m).astype(np.int64)
        return np.clip(ix, 0, self.nx - 1), np.clip(iy, 0, self.ny - 1)

    def yaw_bin(self, yaw_rad: float) -> int:
        fraction = ((yaw_rad + math.pi) % (2.0 * math.pi)) / (2.0 * math.pi)
        return min(self.yaw_bins - 1, int(fraction * self.yaw_bins))

    def add(self, pose: Pose2D) -> None:
        ix, iy = self._xy_index(pose.x_m, pose.y_m)
        self.counts[int(iy), int(ix), self.yaw_bin(pose.yaw_rad)] += 1
        self.samples += 1

    def counts_along(self, xs_m: npt.NDArray[np.float64], ys_m: npt.NDArray[np.float64],
                     yaw_rad: float) -> npt.NDArray[np.int32]:
        """Sample counts of the cells under the points, in the yaw bin of ``yaw_rad``."""
        ix, iy = self._xy_index(xs_m, ys_m)
        values: npt.NDArray[np.int32] = self.counts[iy, ix, self.yaw_bin(yaw_rad)]
        return values

    @property
    def total_cells(self) -> int:
        return int(self.reachable.sum()) * self.yaw_bins

    def coverage(self) -> float:
        """Fraction (0..1) of reachable (x, y, yaw) cells holding at least one sample."""
        total = self.total_cells
        if total == 0:
            return 0.0
        covered = int(((self.counts > 0) & self.reachable[:, :, None]).sum())
        return covered / total
