"""The shipped warehouse (issue 16): the paper's size, generated from tools/make_warehouse.py,
every room reachable by the robot's footprint, racks that block, and renders that differ."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.sim.spec import load_world
from drivers.sim.world import SimWorld, WorldOptions, open_world
from huskyloc.occupancy import FREE, OccupancyMap

REPO = Path(__file__).resolve().parents[2]
WAREHOUSE = REPO / "config" / "worlds" / "warehouse.yaml"


@pytest.fixture(scope="module")
def warehouse() -> SimWorld:
    world = open_world(WAREHOUSE, WorldOptions(realtime_factor=0))
    yield world
    world.close()


def test_the_shipped_file_is_what_the_generator_writes() -> None:
    done = subprocess.run([sys.executable, str(REPO / "tools" / "make_warehouse.py"), "--check"],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stdout + done.stderr


def test_warehouse_has_the_papers_size_and_is_furnished() -> None:
    spec = load_world(WAREHOUSE)
    x0, y0, x1, y1 = spec.bounds()
    assert (x1 - x0, y1 - y0) == (30.0, 40.0)
    assert len(spec.lights) == 8 and len({light.diffuse for light in spec.lights}) >= 6  # varied lighting
    assert len([o for o in spec.objects if o.name.endswith("_kick")]) == 14  # 14 rack blocks
    assert all(spec.materials[m].texture != "flat" for m in spec.outline_materials)
    assert len(spec.posters) >= 30


def test_every_room_is_reachable_with_the_robots_footprint(warehouse: SimWorld) -> None:
    grid = warehouse.occupancy()
    omap = OccupancyMap.from_pixels(grid.pixels, grid.resolution_m, (*grid.origin_xy, 0.0))
    radius_m = 0.5 * 0.67 + 0.05  # half the robot's width and a margin: it can pass doors sideways-on
    free = (omap.inflate(radius_m).grid == FREE).astype(np.uint8)
    _, labels = cv2.connectedComponents(free, connectivity=4)

    def label(x_m: float, y_m: float) -> int:
        row, col = omap.world_to_cell(x_m, y_m)
        value = int(labels[int(row), int(col)])
        assert value != 0, f"({x_m}, {y_m}) is not free on the inflated map"
        return value

    hall = label(15.0, 3.0)  # the robot's start, in the loading area
    for where in ((4.5, 36.0), (24.3, 36.0), (4.6, 13.0), (16.6, 25.0), (15.0, 19.0)):  # office, bay, aisles
        assert label(*where) == hall, f"{where} is cut off from the loading area"
    rack_row, rack_col = omap.world_to_cell(2.6, 12.0)
    assert omap.grid[int(rack_row), int(rack_col)] != FREE  # a rack blocks


def test_places_look_different(warehouse: SimWorld) -> None:
    # two aisles side by side must not render alike, or the map cannot tell them apart
    a = warehouse.render(4.6, 12.0, np.pi / 2, width=64, height=48).astype(np.int16)
    b = warehouse.render(8.6, 12.0, np.pi / 2, width=64, height=48).astype(np.int16)
    assert np.mean(np.abs(a - b)) > 10.0
