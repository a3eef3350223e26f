"""The waypoint file (``config/waypoints/*.yaml``) and its check against the occupancy map.

::

    frame: map            # the only frame supported: points are map-frame metres
    mode: loop            # loop: 1..n, 1..n, ...   patrol: 1..n, n-1..1, 2..n, ...
    loops: 1              # passes over the route; 0 = until stopped (SIGTERM)
    waypoints:
      - {x_m: 1.5, y_m: 1.2, name: hall}
      - [3.0, 1.2]        # [x_m, y_m] is short for the same

Every point must lie in a known-free cell of the map, at least ``nav.footprint_radius_m +
map.inflation_margin_m`` (the room the Husky needs to turn in place) from anything not free;
a file breaking that is rejected before anything moves (DESIGN.md §8.4), with an
:class:`InputError` naming the file and the waypoint. The check of each step while driving is
:class:`huskyloc.safety.StepCorridor` (one rule with capture's map guard).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from huskyloc.errors import InputError
from huskyloc.nav.types import Waypoint
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap

__all__ = ["Route", "load_route", "parse_route", "validate_route"]


@dataclass(frozen=True)
class Route:
    waypoints: tuple[Waypoint, ...]
    mode: Literal["loop", "patrol"] = "loop"
    loops: int = 1
    source: str = "<route>"

    def visits(self) -> Iterator[Waypoint]:
        """The waypoints in visiting order (endless when ``loops`` is 0). A patrol's legs run
        out, back, out, ...; the turning point is visited once."""
        legs = itertools.count() if self.loops == 0 else range(self.loops)
        points = self.waypoints
        for leg in legs:
            if self.mode == "loop" or len(points) < 2 or leg == 0:
                yield from points
            else:
                yield from (points[-2::-1] if leg % 2 == 1 else points[1:])

    def visit_count(self) -> int | None:
        """Number of visits, or None when endless."""
        if self.loops == 0:
            return None
        if self.mode == "patrol" and len(self.waypoints) > 1:
            return len(self.waypoints) + (self.loops - 1) * (len(self.waypoints) - 1)
        return len(self.waypoints) * self.loops


def load_route(path: str | Path) -> Route:
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{p}: cannot read waypoints: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise InputError(f"{p}: invalid YAML: {exc}") from exc
    return parse_route(data, source=str(p))


def parse_route(data: Any, *, source: str) -> Route:
    if not isinstance(data, dict):
        raise InputError(f"{source}: top level must be a mapping with a 'waypoints' list")
    unknown = sorted(set(data) - {"frame", "mode", "loops", "waypoints"})
    if unknown:
        raise InputError(f"{source}: {unknown[0]}: unknown key (known: frame, loops, mode, waypoints)")
    if data.get("frame", "map") != "map":
        raise InputError(f"{source}: frame: only 'map' is supported, got {data.get('frame')!r}")
    mode = data.get("mode", "loop")
    if mode not in ("loop", "patrol"):
        raise InputError(f"{source}: mode: expected 'loop' or 'patrol', got {mode!r}")
    loops = data.get("loops", 1)
    if isinstance(loops, bool) or not isinstance(loops, int) or loops < 0:
        raise InputError(f"{source}: loops: expected an integer >= 0, got {loops!r}")
    raw = data.get("waypoints")
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{source}: waypoints: expected a non-empty list")
    points = tuple(_parse_point(item, f"{source}: waypoints[{i}]") for i, item in enumerate(raw))
    return Route(points, mode=mode, loops=loops, source=source)


def _parse_point(item: Any, where: str) -> Waypoint:
    name = ""
    if isinstance(item, dict):
        unknown = sorted(set(item) - {"x_m", "y_m", "name"})
        if unknown:
            raise InputError(f"{where}: {unknown[0]}: unknown key (known: name, x_m, y_m)")
        if "x_m" not in item or "y_m" not in item:
            raise InputError(f"{where}: needs x_m and y_m")
        x, y, name = item["x_m"], item["y_m"], str(item.get("name", ""))
    elif isinstance(item, list) and len(item) == 2:
        x, y = item
    else:
        raise InputError(f"{where}: expected {{x_m, y_m}} or [x_m, y_m], got {item!r}")
    for key, value in (("x_m", x), ("y_m", y)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"{where}: {key}: expected a finite number, got {value!r}")
    return Waypoint(float(x), float(y), name)


def validate_route(route: Route, occupancy: OccupancyMap, *, margin_m: float) -> None:
    """Raise :class:`InputError` if any waypoint is outside the map, in an occupied or unknown
    cell, or closer than ``margin_m`` to one (DESIGN.md §8.4)."""
    for i, wp in enumerate(route.waypoints):
        where = f"{route.source}: waypoints[{i}] ({wp.x_m:g}, {wp.y_m:g})"
        if not occupancy.in_bounds(wp.x_m, wp.y_m):
            raise InputError(f"{where}: outside the map {occupancy.source or ''} {occupancy.bounds()}")
        cell = int(occupancy.value_at(wp.x_m, wp.y_m))
        if cell != FREE:
            kind = "an occupied" if cell == OCCUPIED else "an unknown"
            raise InputError(f"{where}: lies in {kind} cell of the map")
        clearance_m = occupancy.clearance_m(wp.x_m, wp.y_m)
        if clearance_m < margin_m:
            raise InputError(f"{where}: only {clearance_m:.2f} m from an occupied/unknown cell "
                             f"(nav.footprint_radius_m + map.inflation_margin_m is {margin_m:g})")
