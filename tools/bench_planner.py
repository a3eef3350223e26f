"""Benchmark the search behind ``nav.planner: grid``: networkx ``astar_path`` (what
:class:`huskyloc.nav.planner.GridPlanner` uses) against scikit-image's ``MCP_Geometric`` on
the same cost grid, and the whole planner (search + simplification) per leg.

Maps: the cabin and apartment sim worlds, rasterised from their world files; cost grid and
open cells as the planner builds them (step corridor 0.4 m, turning clearance 0.7 m);
``--pairs`` random pairs of open cells (fixed seed; a pair in another component counts as a
failed search, as it would on the robot). scikit-image is not a dependency: pass
``--skimage-path DIR`` with it installed there (``pip install --target DIR scikit-image``),
else only networkx is timed. Run: ``python tools/bench_planner.py`` (about 10 s).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np
import structlog

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from drivers.sim.geometry import build_solids
from drivers.sim.mapgen import rasterise
from drivers.sim.spec import load_world
from huskyloc.nav.planner import GridPlanner, NoPathError, PlannerParams
from huskyloc.occupancy import OccupancyMap
from huskyloc.safety import StepCorridor

REPO = Path(__file__).resolve().parent.parent


def world_map(name: str) -> OccupancyMap:
    spec = load_world(REPO / "config" / "worlds" / f"{name}.yaml")
    g = rasterise(spec, build_solids(spec))
    return OccupancyMap.from_pixels(g.pixels, g.resolution_m, (*g.origin_xy, 0.0), source=name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=10)
    parser.add_argument("--skimage-path", default=None, help="a folder with scikit-image installed")
    args = parser.parse_args(argv)
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    mcp_cls = None
    if args.skimage_path:
        sys.path.insert(0, args.skimage_path)
        from skimage.graph import MCP_Geometric

        mcp_cls = MCP_Geometric
    import networkx as nx

    for name in ("cabin", "apartment"):
        occupancy = world_map(name)
        t0 = time.perf_counter()
        planner = GridPlanner(StepCorridor(occupancy, 0.4), PlannerParams(0.7))
        build_s = time.perf_counter() - t0
        cost = planner.cost_grid()
        rng = np.random.default_rng(0)
        rows, cols = np.nonzero(np.isfinite(cost))
        picks = rng.integers(0, rows.size, size=(args.pairs, 2))
        pairs = [((int(rows[a]), int(cols[a])), (int(rows[b]), int(cols[b]))) for a, b in picks]

        def heuristic(a: tuple[int, int], b: tuple[int, int], res_m: float = occupancy.resolution_m) -> float:
            return math.hypot(a[0] - b[0], a[1] - b[1]) * res_m

        t0 = time.perf_counter()
        found = 0
        for s, g in pairs:
            try:
                nx.astar_path(planner.graph, s, g, heuristic=heuristic, weight="weight")
                found += 1
            except nx.NetworkXNoPath:
                pass
        nx_ms = (time.perf_counter() - t0) / len(pairs) * 1e3
        line = (f"{name}: {rows.size} open cells; graph build {build_s * 1e3:.0f} ms; "
                f"networkx astar_path {nx_ms:.1f} ms/search ({found}/{len(pairs)} found)")
        if mcp_cls is not None:
            t0 = time.perf_counter()
            for s, g in pairs:
                mcp = mcp_cls(cost, fully_connected=True)
                costs, _ = mcp.find_costs([s], [g])
                if np.isfinite(costs[g]):
                    mcp.traceback(g)
            line += f"; skimage MCP_Geometric {(time.perf_counter() - t0) / len(pairs) * 1e3:.1f} ms/search"
        xy = occupancy.cell_to_world(rows[picks], cols[picks])
        t0 = time.perf_counter()
        planned = 0
        for k in range(len(pairs)):
            try:
                planner.plan(float(xy[0][k, 0]), float(xy[1][k, 0]), float(xy[0][k, 1]), float(xy[1][k, 1]))
                planned += 1
            except NoPathError:  # an unreachable pair is part of the sample
                pass
        line += f"; GridPlanner.plan {(time.perf_counter() - t0) / len(pairs) * 1e3:.1f} ms/leg"
        sys.stdout.write(line + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
