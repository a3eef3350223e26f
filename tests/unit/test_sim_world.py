"""World files, solids, collision geometry and the occupancy map they rasterise to (no GL)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from drivers.sim.geometry import footprint_polygon, polygons_overlap
from drivers.sim.spec import WorldError, load_world, parse_world
from drivers.sim.world import SimWorld, WorldOptions, open_world
from huskyloc.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap

WORLDS = Path(__file__).resolve().parents[2] / "config" / "worlds"

BOX_WORLD = {
    "name": "boxroom",
    "outline": [[0, 0], [6, 0], [6, 4], [0, 4]],
    "materials": {"red": {"rgb": [0.9, 0.05, 0.05]}, "grey": {"rgb": [0.6, 0.6, 0.6]}},
    "outline_materials": "grey",
    "objects": [{"type": "box", "name": "crate", "center": [4.5, 2.0], "size": [0.6, 0.6, 1.0],
                 "material": "red"}],
    "robot": {"start": [1.0, 2.0, 0.0]},
}


@pytest.fixture(scope="module")
def cabin() -> SimWorld:
    world = open_world(WORLDS / "cabin.yaml", WorldOptions(realtime_factor=0))
    yield world
    world.close()


def test_shipped_worlds_have_the_paper_sizes() -> None:
    sizes = {}
    for name in ("cabin", "apartment"):
        spec = load_world(WORLDS / f"{name}.yaml")
        x0, y0, x1, y1 = spec.bounds()
        sizes[name] = (x1 - x0, y1 - y0)
        assert spec.camera.height_m == 0.5
        assert len(spec.posters) >= 6 and len(spec.objects) >= 10
        # every wall face of the outline has a textured, not bare, material
        assert all(spec.materials[m].texture != "flat" for m in spec.outline_materials)
        assert len(set(spec.outline_materials)) >= 4
    assert sizes["cabin"] == (7.0, 15.0)
    assert sizes["apartment"] == (8.0, 8.0)


@pytest.mark.parametrize(("patch", "key"), [
    ({"colour": 1}, "colour"),
    ({"outline": [[0, 0], [0, 4], [6, 4], [6, 0]]}, "outline"),
    ({"outline_materials": "nope"}, "outline_materials[0]"),
    ({"objects": [{"type": "sofa", "center": [1, 1], "size": [1, 1, 1]}]}, "objects[0].type"),
    ({"objects": [{"type": "box", "center": [1, 1], "size": [1, -1, 1]}]}, "objects[0].size[1]"),
    ({"materials": {"x": {"texture": "marble"}}}, "materials.x.texture"),
    ({"robot": {"start": [0, 0, 0]}}, "robot.start"),
])
def test_bad_world_files_name_the_key(tmp_path: Path, patch: dict[str, object], key: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**BOX_WORLD, **patch}), encoding="utf-8")
    with pytest.raises(WorldError) as caught:
        open_world(path, WorldOptions(realtime_factor=0)).close()
    assert caught.value.key_path == key
    assert str(path) in str(caught.value)


def test_separating_axis_overlap() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert polygons_overlap(square, square + 0.5)
    assert not polygons_overlap(square, square + np.array([1.01, 0]))
    diamond = np.array([[1.6, 0.5], [2.1, 1.0], [1.6, 1.5], [1.1, 1.0]])  # clear of the square
    assert not polygons_overlap(square, diamond)
    assert polygons_overlap(square, diamond - np.array([0.2, 0]))


def test_footprint_collision_matches_geometry() -> None:
    world = open_world(parse_world(BOX_WORLD, "<box>"), WorldOptions(realtime_factor=0))
    try:
        half_length = world.spec.robot.length_m / 2
        # the crate spans x 4.2..4.8; the footprint front reaches x + half_length
        assert not world.checker.collides(4.2 - half_length - 0.01, 2.0, 0.0)
        assert world.checker.hits(4.2 - half_length + 0.01, 2.0, 0.0) == ["crate"]
        assert "outside" in world.checker.hits(0.2, 2.0, 0.0) or world.checker.collides(0.2, 2.0, 0.0)
        assert world.checker.collides(1.0, 2.0, 0.0) is False
        # turning on the spot near the crate: a diagonal footprint is longer
        x = 4.2 - half_length - 0.05
        assert world.checker.collides(x, 2.0, math.radians(30))
    finally:
        world.close()


def test_map_marks_obstacles_and_unknown_outside(cabin: SimWorld, tmp_path: Path) -> None:
    omap = OccupancyMap.load(cabin.write_map(tmp_path))
    assert omap.resolution_m == pytest.approx(0.05)
    assert omap.value_at(3.5, 5.6) == FREE  # the start pose
    assert omap.value_at(2.4, 0.3) == OCCUPIED  # kitchen counter
    assert omap.value_at(3.5, 8.5) == OCCUPIED  # the wall between living room and bedroom
    assert omap.value_at(2.2, 8.5) == FREE  # ... except at its door
    assert omap.value_at(2.8, 6.8) == FREE  # rugs do not block
    assert omap.value_at(-0.3, 5.0) == UNKNOWN and not omap.is_free(100.0, 100.0)
    x0, y0, x1, y1 = omap.bounds()
    assert x0 <= -0.12 and y0 <= -0.12 and x1 >= 7.12 and y1 >= 15.12
    grid = cabin.occupancy()  # the same map in memory
    in_memory = OccupancyMap.from_pixels(grid.pixels, grid.resolution_m, (*grid.origin_xy, 0.0))
    assert np.array_equal(in_memory.grid, omap.grid) and in_memory.bounds() == pytest.approx(omap.bounds())


def test_sampled_poses_are_free_in_map_and_geometry(cabin: SimWorld, tmp_path: Path) -> None:
    omap = OccupancyMap.load(cabin.write_map(tmp_path))
    poses = cabin.sample_free_poses(np.random.default_rng(7), 400)
    assert poses.shape == (400, 3)
    assert all(omap.is_free(x, y) for x, y, _ in poses)
    for x, y, yaw in poses[:100]:
        robot = footprint_polygon(cabin.spec, x, y, yaw)
        assert all(omap.is_free(px, py) or omap.value_at(px, py) == OCCUPIED for px, py in robot)
        assert not cabin.checker.collides(x, y, yaw)
    # uniform over the free space: every room gets samples, and yaw covers the circle
    assert (poses[:, 1] < 3.5).any() and (poses[:, 1] > 11).any() and (poses[:, 0] > 4.2).any()
    assert np.ptp(poses[:, 2]) > 5.5


def test_sampling_is_reproducible(cabin: SimWorld) -> None:
    a = cabin.sample_free_poses(np.random.default_rng(1), 20)
    b = cabin.sample_free_poses(np.random.default_rng(1), 20)
    c = cabin.sample_free_poses(np.random.default_rng(2), 20)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
