#!/usr/bin/env python3
"""Write config/worlds/warehouse.yaml: a 30 × 40 m warehouse like the paper's (1,200 m²).

    python tools/make_warehouse.py            # rewrites config/worlds/warehouse.yaml
    python tools/make_warehouse.py --check    # exit 1 if the shipped file differs

Layout (x east, y north, metres): a loading area along the south wall with four roll-up doors
and pallets waiting; two blocks of seven storage racks (y 8–18 and 20–30) with a cross aisle,
each aisle's uprights in its own colour with a sign at both ends and a painted floor line; an
office in the north-west and a maintenance bay in the north-east, each behind a wall with doors.
Racks are built from boxes (uprights, beams, pallet loads), not the bookcase type, so the scene
stays a few hundred geoms and renders about as fast as the cabin (tools/bench_world_render.py).
Deterministic: the same file every time (seeded).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

OUT = Path(__file__).resolve().parents[1] / "config" / "worlds" / "warehouse.yaml"
WIDTH_M, DEPTH_M = 30.0, 40.0
RACK_XS_M = (2.6, 6.6, 10.6, 14.6, 18.6, 22.6, 26.6)  # rack centre lines; aisles 2.8 m wide between
RACK_BLOCKS_Y_M = ((8.0, 18.0), (20.0, 30.0))
RACK_DEPTH_M, RACK_HEIGHT_M, BAY_M = 1.2, 4.2, 2.0
AISLE_COLOURS = ([0.95, 0.5, 0.1], [0.15, 0.35, 0.8], [0.15, 0.6, 0.25], [0.9, 0.8, 0.1],
                 [0.75, 0.15, 0.15], [0.5, 0.25, 0.65], [0.55, 0.55, 0.58])
LOADS = ("cardboard", "crate", "wrap_blue", "wrap_white", "cardboard_dark", "crate_red")


def materials() -> dict[str, dict[str, Any]]:
    m: dict[str, dict[str, Any]] = {
        "concrete": {"texture": "noise", "rgb1": [0.62, 0.62, 0.6], "rgb2": [0.5, 0.5, 0.49], "repeat_m": 2.0},
        "ceiling": {"texture": "noise", "rgb1": [0.8, 0.8, 0.82], "rgb2": [0.7, 0.7, 0.72],
                    "repeat_m": 3.0},
        "cladding_grey": {"texture": "stripes", "rgb1": [0.72, 0.74, 0.76], "rgb2": [0.6, 0.62, 0.64],
                          "repeat_m": 0.6},
        "cladding_blue": {"texture": "stripes", "rgb1": [0.3, 0.45, 0.65], "rgb2": [0.22, 0.35, 0.55],
                          "repeat_m": 0.6},
        "cladding_green": {"texture": "stripes", "rgb1": [0.35, 0.55, 0.4], "rgb2": [0.25, 0.45, 0.32],
                           "repeat_m": 0.6},
        "blockwork": {"texture": "bricks", "rgb1": [0.75, 0.74, 0.7], "rgb2": [0.55, 0.54, 0.5], "repeat_m": 1.6},
        "blockwork_red": {"texture": "bricks", "rgb1": [0.6, 0.32, 0.25], "rgb2": [0.8, 0.78, 0.72],
                          "repeat_m": 1.4},
        "dock_yellow": {"texture": "zigzag", "rgb1": [0.9, 0.78, 0.15], "rgb2": [0.15, 0.15, 0.15],
                        "repeat_m": 1.0},
        "office_paint": {"texture": "gradient", "rgb1": [0.85, 0.82, 0.7], "rgb2": [0.7, 0.66, 0.55],
                         "repeat_m": 2.5},
        "office_paper": {"texture": "dots", "rgb1": [0.75, 0.8, 0.9], "rgb2": [0.95, 0.95, 0.97], "repeat_m": 0.5},
        "bay_paint": {"texture": "checker", "rgb1": [0.3, 0.3, 0.32], "rgb2": [0.85, 0.6, 0.15], "repeat_m": 0.8},
        "bay_wall": {"texture": "noise", "rgb1": [0.45, 0.5, 0.55], "rgb2": [0.35, 0.4, 0.45], "repeat_m": 1.0},
        "cardboard": {"texture": "noise", "rgb1": [0.72, 0.55, 0.35], "rgb2": [0.6, 0.45, 0.28], "repeat_m": 0.5},
        "cardboard_dark": {"texture": "stripes", "rgb1": [0.55, 0.4, 0.25], "rgb2": [0.7, 0.55, 0.35],
                           "repeat_m": 0.4},
        "crate": {"texture": "planks", "rgb1": [0.78, 0.62, 0.4], "rgb2": [0.5, 0.36, 0.2], "repeat_m": 0.6},
        "crate_red": {"texture": "planks", "rgb1": [0.65, 0.25, 0.2], "rgb2": [0.4, 0.15, 0.12], "repeat_m": 0.6},
        "wrap_blue": {"texture": "stripes", "rgb1": [0.5, 0.65, 0.85], "rgb2": [0.85, 0.9, 0.95], "repeat_m": 0.3},
        "wrap_white": {"texture": "checker", "rgb1": [0.92, 0.92, 0.9], "rgb2": [0.75, 0.78, 0.8], "repeat_m": 0.4},
        "beam_orange": {"rgb": [0.95, 0.45, 0.1]},
        "steel": {"texture": "gradient", "rgb1": [0.8, 0.82, 0.84], "rgb2": [0.5, 0.52, 0.55], "repeat_m": 2.0},
        "floor_line": {"rgb": [0.95, 0.85, 0.1]},
        "black": {"rgb": [0.08, 0.08, 0.1]},
        "forklift": {"texture": "checker", "rgb1": [0.95, 0.7, 0.05], "rgb2": [0.15, 0.15, 0.15], "repeat_m": 0.5},
        "drum_blue": {"texture": "stripes", "rgb1": [0.1, 0.25, 0.6], "rgb2": [0.2, 0.35, 0.7], "repeat_m": 0.3},
        "drum_red": {"texture": "stripes", "rgb1": [0.7, 0.1, 0.1], "rgb2": [0.8, 0.2, 0.15], "repeat_m": 0.3},
        "desk_wood": {"texture": "wood", "rgb1": [0.6, 0.42, 0.25], "rgb2": [0.4, 0.26, 0.14], "repeat_m": 0.8},
        "navy": {"rgb": [0.1, 0.15, 0.4]},
        "white": {"rgb": [0.95, 0.95, 0.95]},
    }
    for i, rgb in enumerate(AISLE_COLOURS):
        m[f"upright{i}"] = {"rgb": rgb}
    return m


def rack_block(index: int, aisle: int, x_m: float, y0_m: float, y1_m: float, rng: np.random.Generator
               ) -> list[dict[str, Any]]:
    """Uprights, beams and pallet loads of one rack block, its long axis along y."""
    name = f"rack{index}"
    half_depth = RACK_DEPTH_M / 2
    objects: list[dict[str, Any]] = [
        # a kick plate over the whole footprint: the rack blocks the robot everywhere under it
        {"type": "box", "name": f"{name}_kick", "center": [x_m, (y0_m + y1_m) / 2],
         "size": [RACK_DEPTH_M, y1_m - y0_m, 0.12], "material": f"upright{aisle}"}]
    bays = round((y1_m - y0_m) / BAY_M)
    for k in range(bays + 1):
        y = y0_m + k * BAY_M
        y = min(max(y, y0_m + 0.05), y1_m - 0.05)
        objects.append({"type": "box", "name": f"{name}_post{k}", "center": [x_m, round(y, 3)],
                        "size": [RACK_DEPTH_M, 0.1, RACK_HEIGHT_M], "material": f"upright{aisle}"})
    levels = (0.12, 1.5, 2.9)
    for j, z in enumerate(levels[1:]):
        for side in (-1, 1):
            objects.append({"type": "box", "name": f"{name}_beam{j}{'we'[side > 0]}",
                            "center": [round(x_m + side * (half_depth - 0.05), 3), (y0_m + y1_m) / 2],
                            "size": [0.1, y1_m - y0_m, 0.12], "z_m": z - 0.12, "material": "beam_orange"})
    for k in range(bays):
        for j, z in enumerate(levels):
            if rng.random() < 0.22:  # an empty slot now and then: what a real rack looks like
                continue
            height = float(rng.uniform(0.8, 1.2))
            objects.append({"type": "box", "name": f"{name}_load{k}_{j}",
                            "center": [x_m, round(y0_m + (k + 0.5) * BAY_M, 3)],
                            "size": [RACK_DEPTH_M - 0.2, round(float(rng.uniform(1.3, 1.8)), 2), round(height, 2)],
                            "z_m": z, "material": LOADS[int(rng.integers(0, len(LOADS)))]})
    return objects


def world() -> dict[str, Any]:
    rng = np.random.default_rng(20261217)
    w, d = WIDTH_M, DEPTH_M
    outline = [[0, 0], [10, 0], [20, 0], [w, 0], [w, 13], [w, 26], [w, d], [20, d], [10, d], [0, d], [0, 26],
               [0, 13]]
    outline_materials = ["dock_yellow", "cladding_grey", "dock_yellow", "cladding_blue", "cladding_grey",
                         "bay_wall", "blockwork", "cladding_green", "office_paint", "cladding_green",
                         "blockwork_red", "cladding_blue"]
    walls = [
        # office (north-west, x 0-7, y 33-40): doors into the hall from the south and the east
        {"from": [0, 33], "to": [7, 33], "materials": ["office_paper", "blockwork"], "doors": [[3.0, 1.3]]},
        {"from": [7, 33], "to": [7, 40], "materials": ["office_paper", "blockwork"], "doors": [[2.5, 1.3]]},
        # maintenance bay (north-east, x 22-30, y 32-40): a wide door and a side door
        {"from": [22, 40], "to": [22, 32], "materials": ["bay_paint", "bay_wall"], "doors": [[3.0, 1.4]]},
        {"from": [22, 32], "to": [30, 32], "materials": ["bay_paint", "bay_wall"], "doors": [[2.5, 2.6]]},
    ]
    objects: list[dict[str, Any]] = []
    index = 0
    for y0, y1 in RACK_BLOCKS_Y_M:
        for aisle, x in enumerate(RACK_XS_M):
            objects += rack_block(index, aisle, x, y0, y1, rng)
            index += 1
    # painted lines down the middle of each aisle (flat: they never block)
    for a in range(len(RACK_XS_M) - 1):
        x = (RACK_XS_M[a] + RACK_XS_M[a + 1]) / 2
        objects.append({"type": "rug", "name": f"line{a}", "center": [x, 19.0], "size": [0.08, 22.0, 0.01],
                        "material": "floor_line"})
    objects.append({"type": "rug", "name": "line_dock", "center": [15.0, 6.5], "size": [28.0, 0.1, 0.01],
                    "material": "floor_line"})
    # loading area: pallets waiting, a parked forklift
    for i in range(9):
        cx = round(float(rng.uniform(2.0, 28.0)), 2)
        cy = round(float(rng.uniform(1.8, 5.2)), 2)
        if abs(cx - 15.0) < 2.5:  # keep the robot's start clear
            cx += 5.0
        objects.append({"type": "box", "name": f"pallet{i}", "center": [cx, cy],
                        "size": [1.2, 1.0, round(float(rng.uniform(0.6, 1.6)), 2)],
                        "material": LOADS[int(rng.integers(0, len(LOADS)))]})
    objects += [
        {"type": "box", "name": "forklift", "center": [27.5, 7.5], "size": [1.2, 2.4, 2.1], "material": "forklift"},
        # office
        {"type": "table", "name": "office_desk", "center": [2.0, 37.5], "size": [1.6, 0.8, 0.75],
         "material": "desk_wood", "accent": "black"},
        {"type": "box", "name": "office_chair", "center": [2.0, 36.7], "size": [0.5, 0.5, 0.9], "material": "navy"},
        {"type": "shelf", "name": "office_shelf", "center": [5.2, 39.8], "size": [1.6, 0.35, 1.8],
         "material": "white", "shelves": 4},
        {"type": "box", "name": "filing", "center": [0.3, 34.5], "size": [0.5, 1.4, 1.3], "material": "steel"},
        # maintenance bay
        {"type": "table", "name": "workbench", "center": [26.0, 39.5], "size": [3.0, 0.8, 0.9],
         "material": "steel", "accent": "black"},
        {"type": "box", "name": "tool_cabinet", "center": [29.6, 36.0], "size": [0.6, 1.8, 1.8],
         "material": "drum_red"},
        {"type": "cylinder", "name": "drum1", "center": [23.0, 39.3], "radius_m": 0.3, "height_m": 0.9,
         "material": "drum_blue"},
        {"type": "cylinder", "name": "drum2", "center": [23.7, 39.4], "radius_m": 0.3, "height_m": 0.9,
         "material": "drum_red"},
        {"type": "box", "name": "lift_table", "center": [26.5, 35.0], "size": [1.6, 2.5, 0.5], "material": "forklift"},
    ]
    posters: list[dict[str, Any]] = []
    styles = ("abstract", "stripes", "grid", "circles", "landscape")
    # roll-up loading doors on the south wall
    for i, x in enumerate((4.5, 11.5, 18.5, 25.5)):
        posters.append({"name": f"loading_door{i}", "at": [x, 0.0], "facing_deg": 90, "z_m": 2.0,
                        "size": [3.6, 4.0], "style": "stripes"})
    # aisle signs at both ends of every rack block, and pictures along the side walls
    for b, (y0, y1) in enumerate(RACK_BLOCKS_Y_M):
        for aisle, x in enumerate(RACK_XS_M):
            for end, (y, facing) in enumerate(((y0 - 0.01, -90), (y1 + 0.01, 90))):
                posters.append({"name": f"sign_b{b}a{aisle}e{end}", "at": [x, y], "facing_deg": facing,
                                "z_m": 3.6, "size": [1.0, 0.7], "style": styles[(aisle + 2 * b + end) % 5]})
    for i, y in enumerate((4.0, 11.0, 17.0, 23.0, 29.0)):
        posters.append({"name": f"west{i}", "at": [0.0, y], "facing_deg": 0, "z_m": 2.2, "size": [1.2, 1.0],
                        "style": styles[i % 5]})
        posters.append({"name": f"east{i}", "at": [w, y + 1.5], "facing_deg": 180, "z_m": 2.4,
                        "size": [1.0, 1.4], "style": styles[(i + 3) % 5]})
    posters += [
        {"name": "office_board", "at": [0.0, 37.0], "facing_deg": 0, "z_m": 1.5, "size": [1.2, 0.9],
         "style": "grid"},
        {"name": "bay_safety", "at": [w, 38.0], "facing_deg": 180, "z_m": 1.7, "size": [0.9, 0.9],
         "style": "circles"},
        {"name": "north_banner", "at": [15.0, d], "facing_deg": -90, "z_m": 3.0, "size": [4.0, 1.2],
         "style": "landscape"},
    ]
    # eight lights (the renderer's limit), warm and cool tints: the hall is not evenly lit
    lights = []
    tints = ([0.5, 0.47, 0.4], [0.38, 0.42, 0.5], [0.5, 0.5, 0.45], [0.32, 0.34, 0.38],
             [0.45, 0.4, 0.32], [0.42, 0.46, 0.5], [0.5, 0.44, 0.36], [0.36, 0.4, 0.46])
    for i, (x, y) in enumerate(((5, 5), (15, 5), (25, 5), (8, 16), (22, 16), (8, 27), (22, 27), (15, 36))):
        lights.append({"pos": [x, y, 7.6], "diffuse": tints[i]})
    return {
        "name": "warehouse",
        "description": "30 x 40 m warehouse: loading area, 14 storage racks in 6 aisles, office, maintenance bay",
        "wall_height_m": 8.0, "wall_thickness_m": 0.2, "ambient": 0.3,
        "outline": outline, "outline_materials": outline_materials,
        "floor_material": "concrete", "ceiling_material": "ceiling",
        "materials": materials(), "walls": walls, "objects": objects, "posters": posters, "lights": lights,
        "camera": {"height_m": 0.5, "fovy_deg": 55, "width": 320, "height": 240, "forward_m": 0.35},
        "robot": {"length_m": 0.99, "width_m": 0.67, "height_m": 0.8, "start": [15.0, 3.0, 90]},
    }


HEADER = ("# Generated by tools/make_warehouse.py (edit that, then run it): a 30 x 40 m warehouse like\n"
          "# the paper's. x east, y north, metres; yaw counter-clockwise from +x.\n")


def render_text() -> str:
    class Flow(yaml.SafeDumper):
        pass

    def short_lists(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
        flow = all(not isinstance(v, dict | list) for v in data)
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)

    Flow.add_representer(list, short_lists)
    return HEADER + yaml.dump(world(), Dumper=Flow, sort_keys=False, width=120)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if the shipped file is out of date")
    args = parser.parse_args()
    text = render_text()
    if args.check:
        same = OUT.exists() and OUT.read_text(encoding="utf-8") == text
        print(f"{OUT}: {'up to date' if same else 'out of date: run tools/make_warehouse.py'}")
        return 0 if same else 1
    OUT.write_text(text, encoding="utf-8")
    print(f"{OUT}: written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
