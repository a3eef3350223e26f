"""``huskyloc sim sample``: ``--workers N`` writes the same dataset as one process (same files,
poses and image bytes for a seed); ``--vary-lighting`` changes the lights per sample, drawn from
(seed, sample number) and recorded in ``lighting.csv``; a lit frame leaves the renderer's
lighting as the world file has it for the next one."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("mujoco")

from drivers.sim.render import Lighting
from drivers.sim.spec import parse_world
from drivers.sim.world import WorldOptions, open_world
from huskyloc.cli import main

ROOM = {
    "name": "lit_room",
    "outline": [[0, 0], [6, 0], [6, 5], [0, 5]],
    "materials": {"wall": {"texture": "noise", "rgb1": [0.7, 0.6, 0.5], "rgb2": [0.5, 0.5, 0.6]},
                  "crate": {"rgb": [0.2, 0.4, 0.8]}},
    "outline_materials": "wall",
    "floor_material": "wall",
    "objects": [{"type": "box", "name": "crate", "center": [4.0, 2.5], "size": [0.6, 0.6, 1.0], "material": "crate"}],
    "lights": [{"pos": [2, 2.5, 2.4], "diffuse": [0.3, 0.3, 0.3]},
               {"pos": [4.5, 2.5, 2.4], "diffuse": [0.2, 0.2, 0.2]}],
    "robot": {"start": [1.0, 1.0, 0.0]},
}


def _world_file(tmp_path: Path) -> Path:
    path = tmp_path / "lit_room.yaml"
    path.write_text(yaml.safe_dump(ROOM), encoding="utf-8")
    return path


def _sample(world: Path, out: Path, *extra: str) -> Path:
    assert main(["sim", "sample", "--world", str(world), "--samples", "6", "--seed", "5", "--size", "48x36",
                 "--out", str(out), "--log-level", "warning", *extra]) == 0
    return out


def _rows(dataset: Path) -> list[tuple[str, ...]]:
    with open(dataset / "poses.csv", newline="", encoding="utf-8") as handle:
        # t_unix_s is the wall clock of the writing: everything else must match
        return [(r["index"], r["image"], r["x_m"], r["y_m"], r["yaw_rad"], r["t_mono_s"])
                for r in csv.DictReader(handle)]


def _files(dataset: Path) -> dict[str, bytes]:
    return {p.relative_to(dataset).as_posix(): p.read_bytes() for p in sorted(dataset.rglob("*"))
            if p.is_file() and p.name not in ("poses.csv", "dataset.yaml")}


@pytest.mark.timeout(180)
def test_two_workers_write_what_one_process_writes(tmp_path: Path) -> None:
    world = _world_file(tmp_path)
    one = _sample(world, tmp_path / "one", "--vary-lighting")
    two = _sample(world, tmp_path / "two", "--vary-lighting", "--workers", "2")
    assert len(_rows(one)) == 6
    assert _rows(one) == _rows(two)
    files_one, files_two = _files(one), _files(two)
    assert sorted(files_one) == sorted(files_two)
    assert sum(name.startswith("images/") for name in files_one) == 6
    for name, data in files_one.items():  # images, map, lighting.csv: byte for byte
        assert files_two[name] == data, name


@pytest.mark.timeout(180)
def test_vary_lighting_changes_the_images_not_the_poses_and_records_each_sample(tmp_path: Path) -> None:
    world = _world_file(tmp_path)
    plain = _sample(world, tmp_path / "plain")
    lit = _sample(world, tmp_path / "lit", "--vary-lighting")
    assert _rows(plain) == _rows(lit)
    assert not (plain / "lighting.csv").exists()
    with open(lit / "lighting.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["index"] for r in rows] == [r[0] for r in _rows(lit)]
    assert len({r["scale"] for r in rows}) == 6  # each sample its own draw
    assert all(len(r["light_scales"].split()) == 2 for r in rows)  # one scale per light of the world
    manifest = yaml.safe_load((lit / "dataset.yaml").read_text(encoding="utf-8"))
    assert manifest["lighting"] == {"vary": True, "seed": 5, "file": "lighting.csv"}
    import cv2

    means = [(cv2.imread(str(plain / r[1])).mean(), cv2.imread(str(lit / r[1])).mean())
             for r in _rows(plain)]
    assert max(abs(a - b) for a, b in means) > 5.0  # some sample visibly lighter or darker


def test_lighting_draws_are_a_function_of_the_generator_alone() -> None:
    draw = Lighting.draw(np.random.default_rng([1, 5, 3]), 2)
    assert draw == Lighting.draw(np.random.default_rng([1, 5, 3]), 2)
    assert draw != Lighting.draw(np.random.default_rng([1, 5, 4]), 2)
    assert len(draw.light_scales) == 2
    # the number of lights does not shift the draws after the per-light scales
    assert Lighting.draw(np.random.default_rng([1, 5, 3]), 8).tint_rgb == draw.tint_rgb


def test_a_lit_frame_leaves_the_world_lighting_for_the_next(tmp_path: Path) -> None:
    with open_world(parse_world(ROOM, "<lit>"), WorldOptions(realtime_factor=0)) as world:
        before = world.render(1.5, 2.5, 0.0, width=48, height=36)
        dark = world.render(1.5, 2.5, 0.0, width=48, height=36, lighting=Lighting(scale=0.2, ambient_scale=0.3))
        warm = world.render(1.5, 2.5, 0.0, width=48, height=36, lighting=Lighting(tint_rgb=(1.3, 1.0, 0.7)))
        after = world.render(1.5, 2.5, 0.0, width=48, height=36)
    assert dark.mean() < before.mean() - 10
    blue, red = 0, 2  # BGR
    assert warm[:, :, red].mean() - warm[:, :, blue].mean() > before[:, :, red].mean() - before[:, :, blue].mean()
    assert np.array_equal(before, after)
