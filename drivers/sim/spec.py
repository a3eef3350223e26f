"""The world file (``config/worlds/NAME.yaml``): a room described in metres, loaded into frozen
dataclasses. Everything the renderer draws and the occupancy map marks comes from here, so the
two always agree. See ``docs/simulation.md`` for the full schema; in short::

    name: apartment
    wall_height_m: 2.5
    outline: [[0, 0], [8, 0], [8, 8], [0, 8]]      # counter-clockwise, metres
    outline_materials: [blue_paint, bricks, ...]     # one per edge (or a single one for all)
    walls: [{from: [0, 5], to: [3, 5], materials: [a, b], doors: [[1.0, 1.1]]}]
    materials: {bricks: {texture: bricks, rgb1: [.6, .2, .1], rgb2: [.8, .8, .7], repeat_m: 1.0}}
    objects: [{type: box, name: sofa, center: [2, 1], size: [2.0, 0.9, 0.8], material: red}]
    posters: [{at: [0, 3], facing_deg: 0, z_m: 1.3, size: [0.6, 0.8]}]
    lights: [{pos: [4, 4, 2.4]}]
    camera: {height_m: 0.5, fovy_deg: 55, width: 320, height: 240, forward_m: 0.35}
    robot: {length_m: 0.99, width_m: 0.67, start: [1.5, 1.5, 0]}

Errors raise :class:`WorldError` naming the file and the key path (the typed YAML access
behind them is :mod:`drivers.sim.world_yaml`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar, cast

import yaml

from drivers.sim.world_yaml import Convert, KeyReader, WorldError, converters

__all__ = [
    "BUILTIN_TEXTURES",
    "GENERATED_TEXTURES",
    "OBJECT_TYPES",
    "CameraSpec",
    "LightSpec",
    "MaterialSpec",
    "ObjectSpec",
    "PosterSpec",
    "RobotSpec",
    "WallSpec",
    "WorldError",
    "WorldSpec",
    "load_world",
    "parse_world",
]

BUILTIN_TEXTURES = ("flat", "checker", "gradient")
GENERATED_TEXTURES = ("bricks", "stripes", "tiles", "dots", "wood", "noise", "planks", "zigzag")
OBJECT_TYPES = ("box", "table", "shelf", "cylinder", "rug")

Rgb = tuple[float, float, float]
Vec2 = tuple[float, float]
T = TypeVar("T")


@dataclass(frozen=True)
class MaterialSpec:
    name: str
    texture: str = "flat"
    rgb1: Rgb = (0.7, 0.7, 0.7)
    rgb2: Rgb = (0.3, 0.3, 0.3)
    repeat_m: float = 1.0
    specular: float = 0.1


@dataclass(frozen=True)
class WallSpec:
    """A straight wall segment; ``doors`` are (offset_m from ``start``, width_m) openings."""

    start: Vec2
    end: Vec2
    materials: tuple[str, str]  # left side, right side (seen walking from start to end)
    thickness_m: float
    doors: tuple[tuple[float, float], ...] = ()
    door_height_m: float = 2.05

    @property
    def length_m(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


@dataclass(frozen=True)
class ObjectSpec:
    """Furniture. ``size`` is (x, y, z) extents in the object's frame; ``yaw_deg`` turns it;
    ``z_m`` lifts its bottom off the floor (a wall cabinet, a TV on a stand)."""

    type: str
    name: str
    center: Vec2
    size: tuple[float, float, float]
    yaw_deg: float = 0.0
    material: str = "default"
    accent: str = "default"  # legs of a table, books on a shelf
    obstacle: bool = True
    shelves: int = 4
    z_m: float = 0.0


@dataclass(frozen=True)
class PosterSpec:
    """A flat picture on a wall: ``at`` is a point on the wall surface, ``facing_deg`` the
    direction its front faces (into the room)."""

    name: str
    at: Vec2
    facing_deg: float
    z_m: float
    size: Vec2
    style: str = "abstract"


@dataclass(frozen=True)
class LightSpec:
    pos: tuple[float, float, float]
    diffuse: Rgb = (0.5, 0.5, 0.5)


@dataclass(frozen=True)
class CameraSpec:
    height_m: float = 0.5
    fovy_deg: float = 55.0
    width: int = 320
    height: int = 240
    forward_m: float = 0.35  # camera ahead of the base centre, along the heading


@dataclass(frozen=True)
class RobotSpec:
    """The footprint (a rectangle centred on the base) and the height below which anything
    blocks the robot (so table tops block, door lintels do not)."""

    length_m: float = 0.99
    width_m: float = 0.67
    height_m: float = 0.8
    start: tuple[float, float, float] = (1.0, 1.0, 0.0)  # x_m, y_m, yaw_deg


@dataclass(frozen=True)
class WorldSpec:
    name: str
    source: str
    outline: tuple[Vec2, ...]
    outline_materials: tuple[str, ...]
    walls: tuple[WallSpec, ...]
    materials: Mapping[str, MaterialSpec]
    objects: tuple[ObjectSpec, ...]
    posters: tuple[PosterSpec, ...]
    lights: tuple[LightSpec, ...]
    camera: CameraSpec
    robot: RobotSpec
    wall_height_m: float = 2.5
    wall_thickness_m: float = 0.12
    floor_material: str = "default"
    ceiling_material: str = "default"
    ambient: float = 0.35
    description: str = ""

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the outline (the free space lies inside it)."""
        xs = [p[0] for p in self.outline]
        ys = [p[1] for p in self.outline]
        return min(xs), min(ys), max(xs), max(ys)


def _material(reader: KeyReader, name: str, c: dict[str, Convert]) -> MaterialSpec:
    texture = reader.get("texture", "flat", c["text"])
    if texture not in BUILTIN_TEXTURES + GENERATED_TEXTURES:
        raise reader.error("texture", f"unknown texture {texture!r} "
                           f"(known: {', '.join(BUILTIN_TEXTURES + GENERATED_TEXTURES)})")
    rgb1 = reader.get("rgb1", None, c["rgb"])
    rgb = reader.get("rgb", None, c["rgb"])
    base = rgb1 if rgb1 is not None else rgb if rgb is not None else (0.7, 0.7, 0.7)
    darker = (0.6 * base[0], 0.6 * base[1], 0.6 * base[2])
    spec = MaterialSpec(name=name, texture=texture, rgb1=base,
                        rgb2=reader.get("rgb2", darker, c["rgb"]),
                        repeat_m=reader.get("repeat_m", 1.0, c["positive"]),
                        specular=reader.get("specular", 0.1, c["number"]))
    reader.finish()
    return spec


def _wall(reader: KeyReader, thickness: float, c: dict[str, Convert]) -> WallSpec:
    start = reader.require("from", c["vec2"])
    end = reader.require("to", c["vec2"])
    single = reader.get("material", None, c["text"])
    pair = reader.get("materials", None, lambda v, k: tuple(c["text"](x, f"{k}[{i}]") for i, x in
                                                             enumerate(v if isinstance(v, list) else [v])))
    if pair is not None and len(pair) != 2:
        raise reader.error("materials", "expected [left, right]")
    materials = pair if pair is not None else (single or "default", single or "default")
    raw_doors: Any = reader.get("doors", [], lambda v, k: v)
    if not isinstance(raw_doors, list):
        raise reader.error("doors", "expected a list of [offset_m, width_m]")
    doors = tuple(c["size2"](d, f"{reader.key('doors')}[{i}]") for i, d in enumerate(raw_doors))
    wall = WallSpec(start=start, end=end, materials=materials,
                    thickness_m=reader.get("thickness_m", thickness, c["positive"]), doors=doors,
                    door_height_m=reader.get("door_height_m", 2.05, c["positive"]))
    if wall.length_m <= 0:
        raise reader.error("to", "wall has zero length")
    for i, (offset, width) in enumerate(sorted(doors)):
        if offset + width > wall.length_m + 1e-9:
            raise reader.error(f"doors[{i}]", f"door runs past the wall end ({wall.length_m:.2f} m)")
    reader.finish()
    return wall


def _object(reader: KeyReader, index: int, c: dict[str, Convert]) -> ObjectSpec:
    kind = reader.get("type", "box", c["text"])
    if kind not in OBJECT_TYPES:
        raise reader.error("type", f"unknown object type {kind!r} (known: {', '.join(OBJECT_TYPES)})")
    if kind == "cylinder" and "radius_m" in reader.data:
        radius = reader.get("radius_m", 0.2, c["positive"])
        height = reader.require("height_m", c["positive"])
        size = (2 * radius, 2 * radius, height)
    else:
        size = reader.require("size", c["size3"])
    spec = ObjectSpec(type=kind, name=reader.get("name", f"{kind}{index}", c["text"]),
                      center=reader.require("center", c["vec2"]), size=size,
                      yaw_deg=reader.get("yaw_deg", 0.0, c["number"]),
                      material=reader.get("material", "default", c["text"]),
                      accent=reader.get("accent", "default", c["text"]),
                      obstacle=reader.get("obstacle", kind != "rug", c["boolean"]),
                      shelves=reader.get("shelves", 4, c["integer"]),
                      z_m=reader.get("z_m", 0.0, c["number"]))
    reader.finish()
    return spec


def _poster(reader: KeyReader, index: int, c: dict[str, Convert]) -> PosterSpec:
    spec = PosterSpec(name=reader.get("name", f"poster{index}", c["text"]),
                      at=reader.require("at", c["vec2"]),
                      facing_deg=reader.require("facing_deg", c["number"]),
                      z_m=reader.get("z_m", 1.3, c["positive"]),
                      size=reader.get("size", (0.6, 0.8), c["size2"]),
                      style=reader.get("style", "abstract", c["text"]))
    if spec.style not in ("abstract", "stripes", "grid", "circles", "landscape"):
        raise reader.error("style", f"unknown poster style {spec.style!r}")
    reader.finish()
    return spec


def _list(top: KeyReader, name: str, parse: Callable[[KeyReader, int], T]) -> tuple[T, ...]:
    top.used.add(name)
    raw = top.data.get(name, [])
    if not isinstance(raw, list):
        raise top.error(name, "expected a list")
    return tuple(parse(top.child(name, i), i) for i in range(len(raw)))


def _outline(top: KeyReader, c: dict[str, Convert]) -> tuple[Vec2, ...]:
    raw = top.require("outline", lambda v, k: v)
    if not isinstance(raw, list) or len(raw) < 3:
        raise top.error("outline", "expected a list of at least 3 [x, y] corners")
    outline = tuple(c["vec2"](p, f"outline[{i}]") for i, p in enumerate(raw))
    area2 = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(outline, outline[1:] + outline[:1], strict=True))
    if area2 <= 0:
        raise top.error("outline", "corners must be listed counter-clockwise (positive area)")
    return cast(tuple[Vec2, ...], outline)


def parse_world(data: Any, source: str) -> WorldSpec:
    """Build a :class:`WorldSpec` from parsed YAML; raises :class:`WorldError`."""
    c = converters(source)
    top = KeyReader(data, source, "")
    outline = _outline(top, c)
    thickness = top.get("wall_thickness_m", 0.12, c["positive"])
    top.used.add("materials")
    raw_materials = top.data.get("materials", {})
    if not isinstance(raw_materials, dict):
        raise top.error("materials", "expected a mapping of name -> material")
    materials = {"default": MaterialSpec(name="default")}
    for name in raw_materials:
        materials[str(name)] = _material(top.child("materials").child(name), str(name), c)
    outline_materials = top.get("outline_materials", ("default",), lambda v, k: tuple(
        c["text"](x, f"{k}[{i}]") for i, x in enumerate(v if isinstance(v, list) else [v])))
    if len(outline_materials) not in (1, len(outline)):
        raise top.error("outline_materials", f"expected 1 or {len(outline)} names (one per edge)")
    lights = _list(top, "lights", lambda r, i: _light(r, c))
    if len(lights) > 8:
        raise top.error("lights", "at most 8 lights (OpenGL limit)")
    spec = WorldSpec(
        name=top.get("name", Path(source).stem, c["text"]), source=source, outline=outline,
        outline_materials=tuple(outline_materials) * (len(outline) if len(outline_materials) == 1 else 1),
        walls=_list(top, "walls", lambda r, i: _wall(r, thickness, c)), materials=materials,
        objects=_list(top, "objects", lambda r, i: _object(r, i, c)),
        posters=_list(top, "posters", lambda r, i: _poster(r, i, c)),
        lights=lights, camera=_camera(top, c), robot=_robot(top, c),
        wall_height_m=top.get("wall_height_m", 2.5, c["positive"]), wall_thickness_m=thickness,
        floor_material=top.get("floor_material", "default", c["text"]),
        ceiling_material=top.get("ceiling_material", "default", c["text"]),
        ambient=top.get("ambient", 0.35, c["number"]),
        description=top.get("description", "", c["text"]))
    top.finish()
    _check_material_names(spec)
    return spec


def _light(reader: KeyReader, c: dict[str, Convert]) -> LightSpec:
    spec = LightSpec(pos=reader.require("pos", c["vec3"]),
                     diffuse=reader.get("diffuse", (0.5, 0.5, 0.5), c["rgb"]))
    reader.finish()
    return spec


def _camera(top: KeyReader, c: dict[str, Convert]) -> CameraSpec:
    top.used.add("camera")
    if "camera" not in top.data:
        return CameraSpec()
    r = top.child("camera")
    spec = CameraSpec(height_m=r.get("height_m", 0.5, c["positive"]),
                      fovy_deg=r.get("fovy_deg", 55.0, c["positive"]),
                      width=r.get("width", 320, c["integer"]), height=r.get("height", 240, c["integer"]),
                      forward_m=r.get("forward_m", 0.35, c["number"]))
    if not spec.fovy_deg < 170:
        raise r.error("fovy_deg", "must be < 170")
    r.finish()
    return spec


def _robot(top: KeyReader, c: dict[str, Convert]) -> RobotSpec:
    top.used.add("robot")
    if "robot" not in top.data:
        return RobotSpec()
    r = top.child("robot")
    spec = RobotSpec(length_m=r.get("length_m", 0.99, c["positive"]),
                     width_m=r.get("width_m", 0.67, c["positive"]),
                     height_m=r.get("height_m", 0.8, c["positive"]),
                     start=r.get("start", (1.0, 1.0, 0.0), c["vec3"]))
    r.finish()
    return spec


def _check_material_names(spec: WorldSpec) -> None:
    def check(name: str, key: str) -> None:
        if name not in spec.materials:
            raise WorldError(spec.source, key, f"unknown material {name!r}")
    for i, name in enumerate(spec.outline_materials):
        check(name, f"outline_materials[{i}]")
    for i, wall in enumerate(spec.walls):
        for name in wall.materials:
            check(name, f"walls[{i}].materials")
    for i, obj in enumerate(spec.objects):
        check(obj.material, f"objects[{i}].material")
        check(obj.accent, f"objects[{i}].accent")
    check(spec.floor_material, "floor_material")
    check(spec.ceiling_material, "ceiling_material")


def load_world(path: str | Path) -> WorldSpec:
    """Read and validate a world file."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise WorldError(source, "", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise WorldError(source, "", f"invalid YAML: {exc}") from exc
    return parse_world(data, source)

