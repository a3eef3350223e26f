"""Rasterise a world's blocking solids into a ROS ``map_server`` occupancy map (PGM + YAML).

Pixels: 254 free (inside the room outline), 0 occupied (the footprint of every solid that
blocks the robot, walls included), 205 unknown (outside the outline). A cell is marked
occupied if an obstacle touches it at all (filled polygon plus its outline), so the map errs
on the safe side of the exact geometry the simulator collides with. Row 0 is the top of the
map (largest y) and ``origin`` is the lower-left corner, as map_server expects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from drivers.sim.geometry import Solid
from drivers.sim.spec import WorldSpec

__all__ = ["PIXEL_FREE", "PIXEL_OCCUPIED", "PIXEL_UNKNOWN", "GridMap", "rasterise", "write_map"]

PIXEL_FREE = 254
PIXEL_OCCUPIED = 0
PIXEL_UNKNOWN = 205
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
_SHIFT_BITS = 4  # sub-pixel precision for cv2 polygon drawing


@dataclass(frozen=True)
class GridMap:
    pixels: npt.NDArray[np.uint8]
    resolution_m: float
    origin_xy: tuple[float, float]

    def bounds(self) -> tuple[float, float, float, float]:
        h, w = self.pixels.shape
        ox, oy = self.origin_xy
        return ox, oy, ox + w * self.resolution_m, oy + h * self.resolution_m


def rasterise(spec: WorldSpec, solids: list[Solid] | tuple[Solid, ...], *, resolution_m: float = 0.05,
              margin_m: float = 0.5) -> GridMap:
    """The occupancy image of a world (the room outline plus ``margin_m`` all round)."""
    x0, y0, x1, y1 = spec.bounds()
    ox = math.floor((x0 - margin_m) / resolution_m) * resolution_m
    oy = math.floor((y0 - margin_m) / resolution_m) * resolution_m
    width = math.ceil((x1 + margin_m - ox) / resolution_m)
    height = math.ceil((y1 + margin_m - oy) / resolution_m)
    pixels = np.full((height, width), PIXEL_UNKNOWN, np.uint8)
    scale = float(1 << _SHIFT_BITS)

    def to_pixels(points: npt.NDArray[np.float64]) -> npt.NDArray[np.int32]:
        # cv2 puts integer coordinates at pixel centres; cell c spans [c, c+1) in cell units
        cols = (points[:, 0] - ox) / resolution_m - 0.5
        rows = height - (points[:, 1] - oy) / resolution_m - 0.5
        return np.round(np.stack([cols, rows], axis=1) * scale).astype(np.int32)

    outline = to_pixels(np.array(spec.outline, dtype=np.float64))
    cv2.fillPoly(pixels, [outline], PIXEL_FREE, cv2.LINE_8, _SHIFT_BITS)
    for solid in solids:
        if not solid.blocks:
            continue
        poly = to_pixels(solid.footprint())
        cv2.fillPoly(pixels, [poly], PIXEL_OCCUPIED, cv2.LINE_8, _SHIFT_BITS)
        cv2.polylines(pixels, [poly], True, PIXEL_OCCUPIED, 1, cv2.LINE_8, _SHIFT_BITS)
    return GridMap(pixels=pixels, resolution_m=resolution_m, origin_xy=(ox, oy))


def write_map(grid: GridMap, out_dir: str | Path, name: str) -> Path:
    """Write ``NAME.pgm`` and ``NAME.yaml`` (map_server format) to ``out_dir``; returns the YAML."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    image = out / f"{name}.pgm"
    if not cv2.imwrite(str(image), grid.pixels):
        raise OSError(f"{image}: cannot write")
    meta = {"image": image.name, "mode": "trinary", "resolution": grid.resolution_m,
            "origin": [round(grid.origin_xy[0], 6), round(grid.origin_xy[1], 6), 0.0], "negate": 0,
            "occupied_thresh": OCCUPIED_THRESH, "free_thresh": FREE_THRESH}
    path = out / f"{name}.yaml"
    path.write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
    return path
