"""huskyloc.occupancy: map_server loading (trinary, negate), transforms, inflation, sampling."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from huskyloc.errors import InputError
from huskyloc.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap


def _write(tmp_path: Path, pixels: np.ndarray, **meta: object) -> Path:
    cv2.imwrite(str(tmp_path / "m.pgm"), pixels)
    data = {"image": "m.pgm", "resolution": 0.1, "origin": [-1.0, -2.0, 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196, **meta}
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def _room(h: int = 20, w: int = 30) -> np.ndarray:
    pixels = np.full((h, w), 254, np.uint8)
    pixels[0, :] = pixels[-1, :] = pixels[:, 0] = pixels[:, -1] = 0
    pixels[5:8, 20:23] = 205
    return pixels


def test_trinary_and_transforms(tmp_path: Path) -> None:
    pixels = _room()
    pixels[2, 3] = 0  # one occupied cell at row 2 (from the top), column 3
    omap = OccupancyMap.load(_write(tmp_path, pixels))
    assert omap.grid.shape == (20, 30)
    assert omap.bounds() == pytest.approx((-1.0, -2.0, 2.0, 0.0))
    # row 2 from the top is y in [-2 + 17*0.1, -2 + 18*0.1)
    x, y = omap.cell_to_world(2, 3)
    assert (float(x), float(y)) == pytest.approx((-1.0 + 0.35, -2.0 + 1.75))
    row, col = omap.world_to_cell(x, y)
    assert (int(row), int(col)) == (2, 3)
    assert omap.value_at(x, y) == OCCUPIED and not omap.is_free(float(x), float(y))
    ux, uy = omap.cell_to_world(6, 21)
    assert omap.value_at(ux, uy) == UNKNOWN and not omap.is_free(float(ux), float(uy))
    assert omap.is_free(0.0, -1.0)
    assert not omap.is_free(5.0, 5.0)  # outside the map


def test_negate_flips_the_meaning(tmp_path: Path) -> None:
    pixels = 255 - _room()
    omap = OccupancyMap.load(_write(tmp_path, pixels, negate=1))
    assert omap.is_free(0.0, -1.0)
    assert omap.value_at(-0.95, -1.0) == OCCUPIED  # the left border column


def test_save_round_trip(tmp_path: Path) -> None:
    omap = OccupancyMap.load(_write(tmp_path, _room()))
    again = OccupancyMap.load(omap.save(tmp_path / "out" / "copy.yaml"))
    assert np.array_equal(again.grid, omap.grid) and again.origin == omap.origin


def test_inflation_grows_obstacles_by_the_radius(tmp_path: Path) -> None:
    omap = OccupancyMap.load(_write(tmp_path, _room(40, 40)))  # 4 x 4 m, walls 1 cell thick
    inflated = omap.inflate(0.3)
    # the wall's inner edge is at x = -1 + 0.1; cells whose centre is closer than 0.3 m go
    assert not inflated.is_free(-1.0 + 0.1 + 0.25, 0.0)
    assert inflated.is_free(-1.0 + 0.1 + 0.36, 0.0)
    assert inflated.value_at(-0.95, 0.0) == OCCUPIED
    assert omap.inflate(0.0).free_mask().sum() == omap.free_mask().sum()
    assert omap.clearance_m(1.0, 0.0) == pytest.approx(1.15, abs=0.06)  # to the unknown patch


def test_segment_and_sampling(tmp_path: Path) -> None:
    pixels = _room(40, 40)
    pixels[:30, 20] = 0  # a wall with a gap at the bottom
    omap = OccupancyMap.load(_write(tmp_path, pixels))
    assert omap.segment_free(-0.5, 1.5, -0.5, -1.5)
    assert not omap.segment_free(-0.5, 1.0, 2.5, 1.0)
    rng = np.random.default_rng(0)
    points = omap.sample_free(rng, 2000)
    assert all(omap.is_free(x, y) for x, y in points)
    # uniform: both halves get samples in proportion to their free area
    left = (points[:, 0] < 1.0).mean()
    assert 0.4 < left < 0.6


def test_rotated_origin(tmp_path: Path) -> None:
    omap = OccupancyMap.load(_write(tmp_path, _room(), origin=[1.0, 1.0, math.pi / 2]))
    x, y = omap.cell_to_world(omap.height_cells - 1, 0)  # lower-left cell
    assert (float(x), float(y)) == pytest.approx((1.0 - 0.05, 1.05))


@pytest.mark.parametrize(("meta", "key"), [
    ({"resolution": -1}, "resolution"), ({"origin": [0, 0]}, "origin"),
    ({"mode": "raw"}, "mode"), ({"image": "missing.pgm"}, "missing.pgm"),
])
def test_bad_maps_name_the_problem(tmp_path: Path, meta: dict[str, object], key: str) -> None:
    with pytest.raises(InputError, match=key):
        OccupancyMap.load(_write(tmp_path, _room(), **meta))


def test_free_constant() -> None:
    assert (FREE, OCCUPIED, UNKNOWN) == (0, 100, -1)
