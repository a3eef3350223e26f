"""The map a verb drives on, loaded once (huskyloc.safety.maps), and the one safety-stop exit
status (huskyloc.errors)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from huskyloc.capture.daemon import CaptureSafetyStopError
from huskyloc.config import load_config
from huskyloc.errors import EXIT_SAFETY_STOP, ConfigError, SafetyStopError
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap
from huskyloc.reconnect import BaseLinkLostError
from huskyloc.safety import load_map, uses_sim_world

REPO = Path(__file__).resolve().parents[2]
REAL = ["base.backend=a200", "beacon.backend=marvelmind", "camera.backend=v4l2"]


def test_a_configured_map_file_is_loaded_and_named_by_its_stem(tmp_path: Path) -> None:
    grid = np.full((20, 30), FREE, dtype=np.int8)
    grid[0, :] = OCCUPIED
    path = OccupancyMap(grid=grid, resolution_m=0.05).save(tmp_path / "hall.yaml")
    place = load_map(load_config(None, [f"map.path={path}"]))  # beats the sim world
    assert place is not None and place.name == "hall" and place.source == str(path)
    assert np.array_equal(place.occupancy.grid, grid)


def test_the_sim_world_map_is_the_opened_worlds_raster_without_opening_it() -> None:
    from drivers.sim.world import WorldOptions, open_world

    config = load_config(REPO / "config" / "sim-apartment.yaml")
    place = load_map(config)
    assert place is not None and place.name == "apartment" and place.source == "sim world apartment"
    with open_world(REPO / "config" / "worlds" / "apartment.yaml", WorldOptions(realtime_factor=0.0)) as world:
        raster = world.occupancy()
    assert place.occupancy.origin == (*raster.origin_xy, 0.0)
    assert place.occupancy.resolution_m == raster.resolution_m
    expected = np.where(raster.pixels == 254, FREE, np.where(raster.pixels == 0, OCCUPIED, -1))
    assert np.array_equal(place.occupancy.grid, expected)


def test_no_map_without_a_file_or_a_sim_device_that_is_opened() -> None:
    assert load_map(load_config(None, REAL)) is None
    config = load_config(None, ["base.backend=a200", "beacon.backend=sim", "camera.backend=v4l2"])
    assert uses_sim_world(config) and not uses_sim_world(config, ["base", "camera"])
    assert load_map(config, opens=["base", "camera"]) is None  # nav without the beacon
    assert load_map(config) is not None


def test_a_bad_world_file_names_the_file(tmp_path: Path) -> None:
    world = tmp_path / "broken.yaml"
    world.write_text("name: broken\noutline: 3\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken\.yaml"):
        load_map(load_config(None, [f"sim.world={world}"]))


def test_every_safety_stop_exits_three() -> None:
    assert EXIT_SAFETY_STOP == 3
    for error in (SafetyStopError("x"), CaptureSafetyStopError("x"), BaseLinkLostError("x")):
        assert error.exit_code == EXIT_SAFETY_STOP
