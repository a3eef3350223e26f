"""The world as solids: one list that both the renderer (MJCF boxes and cylinders) and the
occupancy map (their footprints) are built from, so images and map cannot disagree.

A solid *blocks* the robot when it is an obstacle and its bottom is below the robot's height
(``robot.height_m``): a table top blocks, a door lintel or a poster does not. Collision
checks are exact 2-D separating-axis tests of the footprint rectangle against the blocking
footprints (cylinders as circumscribed 16-gons, so the check is conservative).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.sim.spec import ObjectSpec, WallSpec, WorldSpec

__all__ = ["CollisionChecker", "Solid", "build_solids", "footprint_polygon", "polygons_overlap"]

Polygon = npt.NDArray[np.float64]  # (N, 2), convex, counter-clockwise
CYLINDER_SIDES = 16


@dataclass(frozen=True)
class Solid:
    """A box (``shape="box"``: half extents ``half_xy``, turned by ``yaw_rad``) or an upright
    cylinder (``shape="cylinder"``: radius ``half_xy[0]``) from ``z0_m`` to ``z1_m``."""

    name: str
    shape: str
    center_xy: tuple[float, float]
    half_xy: tuple[float, float]
    z0_m: float
    z1_m: float
    yaw_rad: float
    material: str
    blocks: bool
    #: "uniform" tiles the texture by metres; "stretch" maps it once over each face (posters)
    texture_mode: str = "uniform"

    def footprint(self) -> Polygon:
        cx, cy = self.center_xy
        if self.shape == "cylinder":
            radius = self.half_xy[0] / math.cos(math.pi / CYLINDER_SIDES)
            angles = np.arange(CYLINDER_SIDES) * (2 * math.pi / CYLINDER_SIDES)
            return np.stack([cx + radius * np.cos(angles), cy + radius * np.sin(angles)], axis=1)
        return _rectangle(cx, cy, self.half_xy[0], self.half_xy[1], self.yaw_rad)


def _rectangle(cx: float, cy: float, hx: float, hy: float, yaw_rad: float) -> Polygon:
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.array([[c, -s], [s, c]])
    out: Polygon = local @ rot.T + np.array([cx, cy])
    return out


def footprint_polygon(spec: WorldSpec, x_m: float, y_m: float, yaw_rad: float) -> Polygon:
    """The robot's footprint rectangle at a pose."""
    return _rectangle(x_m, y_m, spec.robot.length_m / 2, spec.robot.width_m / 2, yaw_rad)


def polygons_overlap(a: Polygon, b: Polygon) -> bool:
    """Separating-axis test for two convex polygons (touching counts as overlap)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        pa = a @ normals.T
        pb = b @ normals.T
        if np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))):
            return False
    return True


class CollisionChecker:
    """Footprint-vs-world tests, with an axis-aligned bounding-box pre-filter."""

    def __init__(self, spec: WorldSpec, solids: list[Solid]):
        self.spec = spec
        self.polygons = [s.footprint() for s in solids if s.blocks]
        self.names = [s.name for s in solids if s.blocks]
        if self.polygons:
            self._lo = np.array([p.min(axis=0) for p in self.polygons])
            self._hi = np.array([p.max(axis=0) for p in self.polygons])
        else:
            self._lo = self._hi = np.zeros((0, 2))
        self._outline = np.array(spec.outline, dtype=np.float64)

    def hits(self, x_m: float, y_m: float, yaw_rad: float) -> list[str]:
        """Names of the solids the footprint touches at this pose ('outside' if it leaves the
        room outline)."""
        robot = footprint_polygon(self.spec, x_m, y_m, yaw_rad)
        lo, hi = robot.min(axis=0), robot.max(axis=0)
        near = np.nonzero(np.all(self._lo <= hi, axis=1) & np.all(self._hi >= lo, axis=1))[0]
        hits = [self.names[i] for i in near if polygons_overlap(robot, self.polygons[i])]
        if not all(_inside(self._outline, p) for p in robot):
            hits.append("outside")
        return hits

    def collides(self, x_m: float, y_m: float, yaw_rad: float) -> bool:
        return bool(self.hits(x_m, y_m, yaw_rad))


def _inside(polygon: Polygon, point: npt.NDArray[np.float64]) -> bool:
    """Even-odd point-in-polygon (the outline may be concave)."""
    x, y = float(point[0]), float(point[1])
    inside = False
    n = len(polygon)
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


# -- building solids from the spec ------------------------------------------------------------
def build_solids(spec: WorldSpec) -> list[Solid]:
    """Every solid in the world: walls (with door openings and lintels), furniture, posters,
    floor and ceiling."""
    solids: list[Solid] = []
    solids += _outline_walls(spec)
    for i, wall in enumerate(spec.walls):
        solids += _wall_solids(spec, wall, f"wall{i}")
    for obj in spec.objects:
        solids += _object_solids(spec, obj)
    for poster in spec.posters:
        yaw = math.radians(poster.facing_deg)
        depth = 0.01
        cx = poster.at[0] + math.cos(yaw) * depth / 2
        cy = poster.at[1] + math.sin(yaw) * depth / 2
        w, h = poster.size
        solids.append(Solid(f"poster:{poster.name}", "box", (cx, cy), (depth / 2, w / 2),
                            poster.z_m - h / 2, poster.z_m + h / 2, yaw, f"poster:{poster.name}",
                            blocks=False, texture_mode="stretch"))
    x0, y0, x1, y1 = spec.bounds()
    t = spec.wall_thickness_m
    centre = ((x0 + x1) / 2, (y0 + y1) / 2)
    half = ((x1 - x0) / 2 + t, (y1 - y0) / 2 + t)
    solids.append(Solid("floor", "box", centre, half, -0.05, 0.0, 0.0, spec.floor_material, False))
    solids.append(Solid("ceiling", "box", centre, half, spec.wall_height_m, spec.wall_height_m + 0.05,
                        0.0, spec.ceiling_material, False))
    return solids


def _segment_box(name: str, a: tuple[float, float], b: tuple[float, float], offset_m: float,
                 thickness_m: float, z0: float, z1: float, material: str, blocks_below: float) -> Solid:
    """A wall slab along segment a-b, shifted ``offset_m`` to its left (negative: right).

    The slab's local x is the wall normal (pointing left of a-b) and local y runs along it:
    MuJoCo maps a 2-D texture without distortion onto a box's x faces, so the wall faces
    are those."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length = math.hypot(dx, dy)
    yaw = math.atan2(dy, dx) + math.pi / 2
    nx, ny = -dy / length, dx / length
    cx = (a[0] + b[0]) / 2 + nx * offset_m
    cy = (a[1] + b[1]) / 2 + ny * offset_m
    return Solid(name, "box", (cx, cy), (thickness_m / 2, length / 2), z0, z1, yaw,
                 material, blocks=z0 < blocks_below)


def _outline_walls(spec: WorldSpec) -> list[Solid]:
    """One slab per outline edge, just outside the room (the room lies to the left of each
    counter-clockwise edge). Slabs are lengthened at real corners to close them, but not at
    straight joints, where overlapping coplanar faces would flicker."""
    t = spec.wall_thickness_m
    corners = spec.outline
    n = len(corners)
    out = []
    for i in range(n):
        prev, a, b, nxt = corners[i - 1], corners[i], corners[(i + 1) % n], corners[(i + 2) % n]
        grow_a = t if not _collinear(prev, a, b) else 0.0
        grow_b = t if not _collinear(a, b, nxt) else 0.0
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
        a2 = (a[0] - ux * grow_a, a[1] - uy * grow_a)
        b2 = (b[0] + ux * grow_b, b[1] + uy * grow_b)
        out.append(_segment_box(f"outline{i}", a2, b2, -t / 2, t, 0.0, spec.wall_height_m,
                                spec.outline_materials[i], spec.robot.height_m))
    return out


def _collinear(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> bool:
    cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
    return abs(cross) < 1e-9


def _wall_solids(spec: WorldSpec, wall: WallSpec, name: str) -> list[Solid]:
    """Pieces between the doors (one slab per side, so each side has its own material), plus a
    lintel above each door."""
    length = wall.length_m
    ux = (wall.end[0] - wall.start[0]) / length
    uy = (wall.end[1] - wall.start[1]) / length

    def point(s: float) -> tuple[float, float]:
        return wall.start[0] + ux * s, wall.start[1] + uy * s

    cuts = [0.0]
    for offset, width in sorted(wall.doors):
        cuts += [offset, offset + width]
    cuts.append(length)
    t = wall.thickness_m
    solids = []
    h = spec.wall_height_m
    for k in range(0, len(cuts), 2):
        s0, s1 = cuts[k], cuts[k + 1]
        if s1 - s0 < 1e-6:
            continue
        for side, offset in ((0, t / 4), (1, -t / 4)):
            solids.append(_segment_box(f"{name}.{k // 2}.{side}", point(s0), point(s1), offset, t / 2,
                                       0.0, h, wall.materials[side], spec.robot.height_m))
    for j, (offset, width) in enumerate(sorted(wall.doors)):
        if wall.door_height_m < h:
            solids.append(_segment_box(f"{name}.lintel{j}", point(offset), point(offset + width), 0.0, t,
                                       wall.door_height_m, h, wall.materials[0], spec.robot.height_m))
    return solids


def _object_solids(spec: WorldSpec, obj: ObjectSpec) -> list[Solid]:
    sx, sy, sz = obj.size
    yaw = math.radians(obj.yaw_deg)
    below = spec.robot.height_m if obj.obstacle else -math.inf
    cx, cy = obj.center

    lift = obj.z_m

    def part(suffix: str, lx: float, ly: float, hx: float, hy: float, z0: float, z1: float,
             material: str) -> Solid:
        c, s = math.cos(yaw), math.sin(yaw)
        return Solid(f"{obj.name}{suffix}", "box", (cx + c * lx - s * ly, cy + s * lx + c * ly),
                     (hx, hy), lift + z0, lift + z1, yaw, material, blocks=lift + z0 < below)

    if obj.type == "cylinder":
        return [Solid(obj.name, "cylinder", obj.center, (sx / 2, sx / 2), lift, lift + sz, 0.0, obj.material,
                      blocks=lift < below)]
    if obj.type == "rug":
        return [Solid(obj.name, "box", obj.center, (sx / 2, sy / 2), lift, lift + min(sz, 0.01), yaw,
                      obj.material, blocks=False)]
    if obj.type == "table":
        top = min(0.04, sz / 4)
        leg = min(0.03, sx / 8, sy / 8)
        parts = [part("", 0, 0, sx / 2, sy / 2, sz - top, sz, obj.material)]
        for i, (lx, ly) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            parts.append(part(f".leg{i}", lx * (sx / 2 - 2 * leg), ly * (sy / 2 - 2 * leg), leg, leg,
                              0.0, sz - top, obj.accent))
        return parts
    if obj.type == "shelf":
        return _shelf(obj, part)
    return [part("", 0, 0, sx / 2, sy / 2, 0.0, sz, obj.material)]


PartMaker = Callable[[str, float, float, float, float, float, float, str], Solid]


def _shelf(obj: ObjectSpec, make: PartMaker) -> list[Solid]:
    """A bookcase open towards local -y, with coloured books on each board."""
    sx, sy, sz = obj.size
    board = 0.02
    parts = [make(".back", 0, sy / 2 - board / 2, sx / 2, board / 2, 0.0, sz, obj.material),
             make(".left", -sx / 2 + board / 2, 0, board / 2, sy / 2, 0.0, sz, obj.material),
             make(".right", sx / 2 - board / 2, 0, board / 2, sy / 2, 0.0, sz, obj.material)]
    rng = np.random.default_rng(zlib.crc32(obj.name.encode()))
    gap = sz / obj.shelves
    for k in range(obj.shelves + 1):
        z = min(k * gap, sz - board)
        parts.append(make(f".board{k}", 0, 0, sx / 2 - board, sy / 2, z, z + board, obj.material))
        if k == obj.shelves:
            break
        x = -sx / 2 + 2 * board
        n = 0
        while x < sx / 2 - 3 * board:
            width = float(rng.uniform(0.02, 0.06))
            height = float(rng.uniform(0.5, 0.85)) * (gap - board)
            if rng.random() < 0.15:  # leave a gap now and then
                x += width
                continue
            parts.append(make(f".book{k}.{n}", x + width / 2, board / 2, width / 2, sy / 2 - board,
                              z + board, z + board + height, f"book{int(rng.integers(0, 8))}"))
            x += width + 0.003
            n += 1
    return parts
