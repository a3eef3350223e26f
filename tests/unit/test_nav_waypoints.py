"""The waypoint file: parsing, visiting order, and rejection against the occupancy map."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from huskyloc.errors import InputError
from huskyloc.nav.waypoints import load_route, parse_route, validate_route
from huskyloc.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from huskyloc.safety import StepCorridor, load_map

REPO = Path(__file__).resolve().parents[2]


def _room() -> OccupancyMap:
    """4 x 4 m at 5 cm, origin (0, 0): walls round the edge, an unknown patch, a box at (3, 1)."""
    grid = np.full((80, 80), FREE, dtype=np.int8)
    grid[:2, :] = grid[-2:, :] = OCCUPIED
    grid[:, :2] = grid[:, -2:] = OCCUPIED
    grid[10:20, 10:20] = UNKNOWN  # rows 10-20 from the top: y in [3.0, 3.5], x in [0.5, 1.0]
    grid[55:65, 55:65] = OCCUPIED  # y in [0.75, 1.25], x in [2.75, 3.25]
    return OccupancyMap(grid=grid, resolution_m=0.05, origin=(0.0, 0.0, 0.0), source="room.yaml")


def test_parse_both_point_forms_and_defaults() -> None:
    route = parse_route({"waypoints": [{"x_m": 1, "y_m": 2, "name": "a"}, [3.5, 1.0]]}, source="w.yaml")
    assert [(w.x_m, w.y_m, w.name) for w in route.waypoints] == [(1.0, 2.0, "a"), (3.5, 1.0, "")]
    assert route.mode == "loop" and route.loops == 1 and route.visit_count() == 2


@pytest.mark.parametrize(("data", "message"), [
    ({"waypoints": []}, "waypoints: expected a non-empty list"),
    ({"waypoints": [[1, 2]], "speed": 3}, "speed: unknown key"),
    ({"waypoints": [[1, 2]], "frame": "odom"}, "frame: only 'map'"),
    ({"waypoints": [[1, 2]], "loops": -1}, "loops: expected an integer >= 0"),
    ({"waypoints": [[1, 2]], "mode": "zigzag"}, "mode: expected"),
    ({"waypoints": [[1, "x"]]}, r"waypoints\[0\]: y_m: expected a finite number"),
    ({"waypoints": [{"x_m": 1}]}, r"waypoints\[0\]: needs x_m and y_m"),
    ({"waypoints": [[1, 2, 3]]}, r"waypoints\[0\]: expected"),
    ([1, 2], "top level must be a mapping"),
])
def test_bad_files_name_the_file_and_key(data: object, message: str) -> None:
    with pytest.raises(InputError, match=message) as info:
        parse_route(data, source="w.yaml")
    assert str(info.value).startswith("w.yaml")


def test_visiting_order_loop_and_patrol() -> None:
    pts = [[0, 0], [1, 0], [2, 0]]
    loop = parse_route({"waypoints": pts, "loops": 2}, source="w")
    assert [w.x_m for w in loop.visits()] == [0, 1, 2, 0, 1, 2] and loop.visit_count() == 6
    patrol = parse_route({"waypoints": pts, "loops": 3, "mode": "patrol"}, source="w")
    assert [w.x_m for w in patrol.visits()] == [0, 1, 2, 1, 0, 1, 2]
    assert patrol.visit_count() == 7
    endless = parse_route({"waypoints": pts, "loops": 0}, source="w")
    visits = endless.visits()
    assert [next(visits).x_m for _ in range(7)] == [0, 1, 2, 0, 1, 2, 0] and endless.visit_count() is None


@pytest.mark.parametrize(("point", "message"), [
    ([5.0, 1.0], "outside the map"),
    ([-0.2, 1.0], "outside the map"),
    ([3.0, 1.0], "an occupied cell"),
    ([0.75, 3.25], "an unknown cell"),
    ([3.0, 1.5], "only 0.2"),
])
def test_waypoints_in_bad_cells_are_rejected(point: list[float], message: str) -> None:
    route = parse_route({"waypoints": [[2.0, 2.0], point]}, source="w.yaml")
    with pytest.raises(InputError, match=message) as info:
        validate_route(route, _room(), margin_m=0.3)
    assert r"waypoints[1]" in str(info.value)


def test_free_waypoints_pass() -> None:
    validate_route(parse_route({"waypoints": [[2.0, 2.0], [1.0, 1.0]]}, source="w"), _room(), margin_m=0.3)


def test_step_checker_corridor() -> None:
    checker = StepCorridor(_room(), clearance_m=0.3)
    assert checker.segment_free(1.0, 1.0, 2.0, 2.0)
    assert not checker.segment_free(2.0, 1.0, 3.5, 1.0)  # through the box
    assert not checker.segment_free(2.0, 1.45, 3.5, 1.45)  # grazes it: 0.2 m, under 0.3 m
    assert checker.segment_free(2.0, 1.6, 3.5, 1.6)  # 0.35 m off: allowed
    assert not checker.segment_free(2.0, 2.0, 2.0, 4.5)  # off the map
    # beside a wall (0.15 m) the robot may move away, never closer nor along it
    assert checker.segment_free(0.25, 2.0, 1.0, 2.0)
    assert not checker.segment_free(0.25, 2.0, 0.15, 2.5)
    assert not checker.segment_free(0.25, 2.0, 0.25, 2.5)


def test_shipped_apartment_loop_is_valid_on_the_sim_map() -> None:
    from huskyloc.config import load_config

    config = load_config(REPO / "config" / "sim-apartment.yaml")
    route = load_route(REPO / "config" / "waypoints" / "apartment-loop.yaml")
    assert len(route.waypoints) == 8
    place = load_map(config)  # the world's own map, from its file alone
    assert place is not None and place.source == "sim world apartment"
    occupancy = place.occupancy
    validate_route(route, occupancy, margin_m=config.nav.footprint_radius_m + config.map.inflation_margin_m)
    checker = StepCorridor(occupancy, config.nav.step_clearance_m)
    legs = [(4.0, 4.0), *((w.x_m, w.y_m) for w in route.waypoints)]
    assert all(checker.segment_free(*a, *b) for a, b in itertools.pairwise(legs))
