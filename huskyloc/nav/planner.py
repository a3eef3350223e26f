"""A path planner on the occupancy map, for ``nav.planner: grid`` (docs/navigation.md "Planner").

Between the robot's pose and the next waypoint the planner searches the occupancy map inflated
by the step corridor's half-width (``nav.step_clearance_m``: a cell is open when the robot's
centre may pass through it, the same rule the map guard applies to every step), with a
clearance cost so that paths keep to the middle of doors and corridors, and simplifies the
result into straight segments whose corridors the step checker accepts. Algorithm 1 then
drives the segments' vertices (:mod:`huskyloc.nav.follow`).

- clearance: OpenCV's distance transform (:meth:`OccupancyMap.clearance_grid`);
- search: networkx ``astar_path`` on the 8-connected grid of open cells, edge weight = step
  length (m) x the mean cell cost; the straight-line distance is the heuristic (admissible:
  no cell costs less than 1). networkx was measured against scikit-image's ``MCP_Geometric``
  (docs/navigation.md): both plan a cabin leg in well under a step's time, and networkx is one
  pure-Python package where scikit-image brings SciPy, Pillow, imageio and tifffile (about
  20 MB installed against 220 MB) onto the robot;
- simplification: from each vertex, the furthest path point whose corridor is free, preferring
  points with room to turn in place (``turn_clearance_m``), since the robot rotates at each
  vertex and a door is too narrow to turn in.

``GridPlanner(StepCorridor(OccupancyMap.load(p), 0.4), PlannerParams(0.7)).plan(x0, y0, x1, y1)``
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np
import numpy.typing as npt
import structlog

from huskyloc.errors import InputError
from huskyloc.nav.types import Waypoint
from huskyloc.occupancy import OccupancyMap
from huskyloc.safety import StepCorridor

__all__ = ["GridPlanner", "NoPathError", "Plan", "PlannerParams", "check_route_reachable"]

log = structlog.get_logger(__name__)

Cell = tuple[int, int]
Point = tuple[float, float]


class NoPathError(Exception):
    """No path on the inflated map joins the two points."""


@dataclass(frozen=True)
class PlannerParams:
    """``turn_clearance_m``: room to rotate in place (nav.footprint_radius_m +
    map.inflation_margin_m), where vertices go when they can and beyond which clearance costs
    nothing extra; ``clearance_weight``: the extra cost of a cell at the edge of the inflated
    band (the corridor's clearance) over one in the open; ``sight_slack_m``: how much further
    from the band a simplified segment keeps where it can (the step along it is taken on a
    heading up to T_a off, from a start that is an estimate)."""

    turn_clearance_m: float = 0.7
    clearance_weight: float = 3.0
    sight_slack_m: float = 0.05

    def __post_init__(self) -> None:
        if not self.turn_clearance_m >= 0.0 or not self.clearance_weight >= 0.0 or not self.sight_slack_m >= 0.0:
            raise ValueError("turn_clearance_m, clearance_weight and sight_slack_m must be >= 0")


@dataclass(frozen=True)
class Plan:
    """A planned path: ``vertices`` (start, intermediate corners, goal) joined by straight,
    corridor-free segments; ``path_xy`` the grid path they simplify (for plots)."""

    vertices: tuple[Point, ...]
    path_xy: tuple[Point, ...]

    @property
    def length_m(self) -> float:
        return _polyline_m(self.vertices)

    @property
    def intermediate(self) -> tuple[Point, ...]:
        """The vertices between the start and the goal."""
        return self.vertices[1:-1]


class GridPlanner:
    """Plans on the map of ``corridor`` (the step check Algorithm 1 applies): a cell is open
    where that check lets the robot's centre be (its inflated ``free_map``), and every segment
    of a plan passes it. Build once per run (the graph takes a fraction of a second), plan per
    leg (milliseconds). :meth:`mark_occupied` closes cells found blocked."""

    def __init__(self, corridor: StepCorridor, params: PlannerParams | None = None):
        params = params or PlannerParams()
        self.occupancy: OccupancyMap = corridor.occupancy
        self.params = params
        self.corridor = corridor
        self.inflation_m = corridor.clearance_m
        #: the stricter check a simplified segment passes where the grid path allows it
        self._sight = StepCorridor(corridor.occupancy, corridor.clearance_m + params.sight_slack_m)
        clearance = self.occupancy.clearance_grid()
        self._clearance = clearance
        self._open: npt.NDArray[np.bool_] = corridor.free_map.free_mask().copy()
        span_m = max(params.turn_clearance_m - self.inflation_m, self.occupancy.resolution_m)
        # 1 in the open, up to 1 + clearance_weight at the edge of the inflated band: the path
        # takes the middle of a door or corridor, where the clearance peaks
        self._cost = 1.0 + params.clearance_weight * np.clip(
            (params.turn_clearance_m - clearance) / span_m, 0.0, 1.0)
        self._graph = self._build_graph()

    # -- public ---------------------------------------------------------------------------------
    def plan(self, x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> Plan:
        """The path from (x0, y0) to (x1, y1); :class:`NoPathError` when none exists."""
        start, goal = (x0_m, y0_m), (x1_m, y1_m)
        start_cell = self._entry_cell(start)
        goal_cell = self._cell(goal)
        if goal_cell is None or goal_cell not in self._graph:
            raise NoPathError(f"({x1_m:g}, {y1_m:g}) is not open on the map inflated by "
                              f"{self.inflation_m:g} m")
        if start_cell is None:
            raise NoPathError(f"no open cell within {self.inflation_m:g} m of the start "
                              f"({x0_m:.2f}, {y0_m:.2f}) that a free corridor reaches")
        res_m = self.occupancy.resolution_m

        def heuristic(a: Cell, b: Cell) -> float:
            return math.hypot(a[0] - b[0], a[1] - b[1]) * res_m

        try:
            cells: list[Cell] = nx.astar_path(self._graph, start_cell, goal_cell, heuristic=heuristic,
                                              weight="weight")
        except nx.NetworkXNoPath as exc:
            raise NoPathError(f"no path from ({x0_m:.2f}, {y0_m:.2f}) to ({x1_m:g}, {y1_m:g}) on the map "
                              f"inflated by {self.inflation_m:g} m") from exc
        rows, cols = np.array([c[0] for c in cells]), np.array([c[1] for c in cells])
        xs, ys = self.occupancy.cell_to_world(rows, cols)
        inner = [(float(x), float(y)) for x, y in zip(xs[1:-1], ys[1:-1], strict=True)]
        path: tuple[Point, ...] = (start, *inner, goal)
        if start_cell != self._cell(start):  # entered from the inflated band, via the entry cell
            path = (start, (float(xs[0]), float(ys[0])), *inner, goal)
        plan = Plan(self._simplify(path), path)
        log.debug("nav.plan", x0_m=round(x0_m, 3), y0_m=round(y0_m, 3), x1_m=x1_m, y1_m=y1_m,
                  vertices=len(plan.vertices), length_m=round(plan.length_m, 3))
        return plan

    def mark_occupied(self, x_m: float, y_m: float, radius_m: float = 0.0) -> int:
        """Close the open cells within ``radius_m`` + the inflation of (x, y) (something the map
        missed stands there); returns how many cells were closed."""
        occ = self.occupancy
        reach_m = radius_m + self.inflation_m
        rows, cols = np.nonzero(self._open)
        cx, cy = occ.cell_to_world(rows, cols)
        near = np.hypot(cx - x_m, cy - y_m) <= reach_m
        closed = [(int(r), int(c)) for r, c in zip(rows[near], cols[near], strict=True)]
        self._open[rows[near], cols[near]] = False
        self._graph.remove_nodes_from(closed)
        log.info("nav.plan_cells_closed", x_m=round(x_m, 3), y_m=round(y_m, 3), cells=len(closed))
        return len(closed)

    def cost_grid(self) -> npt.NDArray[np.float64]:
        """The cost per cell the search uses (inf where closed), e.g. for another search library."""
        return np.where(self._open, self._cost, np.inf)

    @property
    def graph(self) -> nx.Graph[Cell]:
        """The search graph: open cells (row, col), 8-connected, ``weight`` = metres x cost."""
        return self._graph

    def is_open(self, x_m: float, y_m: float) -> bool:
        cell = self._cell((x_m, y_m))
        return cell is not None and bool(self._open[cell])

    # -- internals ------------------------------------------------------------------------------
    def _build_graph(self) -> nx.Graph[Cell]:
        graph: nx.Graph[Cell] = nx.Graph()
        open_ = self._open
        height, width = open_.shape
        rows, cols = np.nonzero(open_)
        graph.add_nodes_from(zip(rows.tolist(), cols.tolist(), strict=True))
        res_m = self.occupancy.resolution_m
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            r0, r1 = 0, height - dr
            c0, c1 = max(0, -dc), width - max(0, dc)
            ok = open_[r0:r1, c0:c1] & open_[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
            if dr and dc:  # a diagonal move also needs both cells it cuts past
                ok &= open_[r0 + dr:r1 + dr, c0:c1] & open_[r0:r1, c0 + dc:c1 + dc]
            rr, cc = np.nonzero(ok)
            rr, cc = rr + r0, cc + c0
            weight = math.hypot(dr, dc) * res_m * 0.5 * (self._cost[rr, cc] + self._cost[rr + dr, cc + dc])
            graph.add_weighted_edges_from(zip(zip(rr.tolist(), cc.tolist(), strict=True),
                                              zip((rr + dr).tolist(), (cc + dc).tolist(), strict=True),
                                              weight.tolist(), strict=True))
        return graph

    def _cell(self, point: Point) -> Cell | None:
        row, col = self.occupancy.world_to_cell(point[0], point[1])
        r, c = int(row), int(col)
        if 0 <= r < self.occupancy.height_cells and 0 <= c < self.occupancy.width_cells:
            return (r, c)
        return None

    def _entry_cell(self, start: Point) -> Cell | None:
        """The start's own cell if open; else (a robot beside a wall, inside the inflated band)
        the nearest open cell that a corridor-free straight move reaches."""
        cell = self._cell(start)
        if cell is not None and cell in self._graph:
            return cell
        rows, cols = np.nonzero(self._open)
        if rows.size == 0:
            return None
        cx, cy = self.occupancy.cell_to_world(rows, cols)
        distance = np.hypot(cx - start[0], cy - start[1])
        limit_m = self.inflation_m + 2 * self.occupancy.resolution_m
        for i in np.argsort(distance, kind="stable")[:64]:
            if distance[i] > limit_m:
                break
            if self.corridor.segment_free(start[0], start[1], float(cx[i]), float(cy[i])):
                return (int(rows[i]), int(cols[i]))
        return None

    def _simplify(self, path: Sequence[Point]) -> tuple[Point, ...]:
        """Greedy line of sight: from each vertex, the furthest path point whose corridor is
        free and that keeps the grid path's clearance, preferring one with room to turn (the
        goal always qualifies)."""
        clearance = np.array([self.occupancy.clearance_m(x, y) for x, y in path])
        last = len(path) - 1
        vertices = [path[0]]
        i = 0
        while i < last:
            # a segment that keeps ``sight_slack_m`` beyond the band if there is one, else one
            # that only passes the step check (a door no wider than the corridor needs)
            j = self._furthest_visible(path, clearance, i, self._sight)
            if j is None:
                j = self._furthest_visible(path, clearance, i, self.corridor)
            # grid neighbours are always joined (the graph only links open cells)
            i = j if j is not None else i + 1
            vertices.append(path[i])
        return self._merge_short(vertices)

    def _furthest_visible(self, path: Sequence[Point], clearance: npt.NDArray[np.float64], i: int,
                          corridor: StepCorridor) -> int | None:
        """The furthest index visible from ``i`` under ``corridor``, preferring one with room to
        turn (the goal always qualifies); None if no later point is visible."""
        last = len(path) - 1
        fallback: int | None = None
        for j in range(last, i, -1):
            turnable = j == last or clearance[j] >= self.params.turn_clearance_m
            if fallback is not None and not turnable:
                continue  # a visible point is known: only a turnable one can beat it
            if not self._visible(path, clearance, i, j, corridor):
                continue
            if turnable:
                return j
            fallback = j
        return fallback

    def _merge_short(self, vertices: list[Point]) -> tuple[Point, ...]:
        """Drop an intermediate vertex within two cells of the next one when the corridor
        without it is free: a turn for a few centimetres is all cost and no use."""
        short_m = 2 * self.occupancy.resolution_m
        k = 1
        while k < len(vertices) - 1:
            a, v, b = vertices[k - 1], vertices[k], vertices[k + 1]
            if math.hypot(b[0] - v[0], b[1] - v[1]) < short_m and self._free(a, b):
                del vertices[k]
            else:
                k += 1
        return tuple(vertices)

    def _visible(self, path: Sequence[Point], clearance: npt.NDArray[np.float64], i: int, j: int,
                 corridor: StepCorridor) -> bool:
        """The segment path[i]→path[j] passes ``corridor``'s check and never comes closer to an
        obstacle than the grid path it replaces (which the clearance cost keeps in the middle
        of doors), up to the turning clearance; one cell of slack for quantisation."""
        a, b = path[i], path[j]
        if not corridor.segment_free(a[0], a[1], b[0], b[1]):
            return False
        required_m = min(float(clearance[i:j + 1].min()), self.params.turn_clearance_m) - self.occupancy.resolution_m
        return self._segment_clearance_m(a, b) >= required_m

    def _segment_clearance_m(self, a: Point, b: Point) -> float:
        occ = self.occupancy
        steps = max(2, math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / (occ.resolution_m / 2)) + 1)
        t = np.linspace(0.0, 1.0, steps)
        rows, cols = occ.world_to_cell(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        inside = (rows >= 0) & (rows < occ.height_cells) & (cols >= 0) & (cols < occ.width_cells)
        if not bool(inside.all()):
            return 0.0
        return float(self._clearance[rows, cols].min())

    def _free(self, a: Point, b: Point) -> bool:
        return self.corridor.segment_free(a[0], a[1], b[0], b[1])

    def _turnable(self, point: Point) -> bool:
        return self.occupancy.clearance_m(point[0], point[1]) >= self.params.turn_clearance_m


def check_route_reachable(waypoints: Sequence[Waypoint], planner: GridPlanner, *, source: str,
                          start: Point | None = None, closed: bool = False) -> list[Plan]:
    """Plan every leg (from ``start`` when known, then waypoint to waypoint, and back to the
    first when the route is ``closed``); :class:`InputError` names the first waypoint no path
    reaches, before anything moves. Returns the plans."""
    plans: list[Plan] = []
    legs: list[tuple[Point, str, int]] = []
    if start is not None:
        legs.append((start, f"the start ({start[0]:.2f}, {start[1]:.2f})", 0))
    for i in range(1, len(waypoints)):
        prev = waypoints[i - 1]
        legs.append(((prev.x_m, prev.y_m), f"waypoints[{i - 1}] ({prev.x_m:g}, {prev.y_m:g})", i))
    if closed and len(waypoints) > 1:
        tail = waypoints[-1]
        legs.append(((tail.x_m, tail.y_m), f"waypoints[{len(waypoints) - 1}] ({tail.x_m:g}, {tail.y_m:g})", 0))
    for origin, origin_name, index in legs:
        wp = waypoints[index]
        try:
            plans.append(planner.plan(origin[0], origin[1], wp.x_m, wp.y_m))
        except NoPathError as exc:
            raise InputError(f"{source}: waypoints[{index}] ({wp.x_m:g}, {wp.y_m:g}): no path reaches it "
                             f"from {origin_name} ({exc})") from exc
    return plans


def _polyline_m(points: Sequence[Point]) -> float:
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(points)))
