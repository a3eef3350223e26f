"""The route over the map (the paper's Figure 8): occupancy grid, the planned paths
(``nav.planner: grid``: each visit's first plan, and its replans thinner), the driven path —
true (beacon) and estimated (the navigator's belief and the pose-source estimates) — and the
waypoints with their T_d circles, numbered by visit as in report.json, reached ones in red
(the legend and the title give the reached count). matplotlib (the ``[plot]`` extra) is
imported here only, with the Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from huskyloc.nav.route import RouteRecorder
from huskyloc.occupancy import FREE, OCCUPIED, OccupancyMap

__all__ = ["plot_route"]


def plot_route(path: Path, recorder: RouteRecorder, occupancy: OccupancyMap | None, *,
               distance_tolerance_m: float, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(8.5, 7), dpi=110)
    try:
        if occupancy is not None:
            _draw_map(ax, occupancy)
        tracks = recorder.tracks
        first = True
        for _visit, plan, reason in recorder.plans:
            xs, ys = [v[0] for v in plan.vertices], [v[1] for v in plan.vertices]
            replan = reason != "start"
            ax.plot(xs, ys, ":" if replan else "-", color="tab:orange", lw=0.8 if replan else 1.6, alpha=0.9,
                    label="planned" if first else None, zorder=2)
            ax.plot(xs[1:-1], ys[1:-1], "o", color="tab:orange", ms=2.5, zorder=2)
            first = False
        if tracks.true:
            ax.plot([p.x_m for p in tracks.true], [p.y_m for p in tracks.true], "-", color="tab:green",
                    lw=1.5, label="true (beacon)")
        if tracks.belief:
            ax.plot([p.x_m for p in tracks.belief], [p.y_m for p in tracks.belief], "--", color="tab:blue",
                    lw=1.0, label="estimated (belief)")
        if tracks.estimates:
            ax.plot([e.x_m for e in tracks.estimates], [e.y_m for e in tracks.estimates], ".", color="tab:blue",
                    ms=4, label="estimates")
        reached = sum(1 for v in recorder.visits if v.reached)
        total = len(recorder.visits)
        labels = {True: f"reached ({reached})", False: f"not reached ({total - reached})"}
        labelled: set[bool] = set()
        stacked: dict[tuple[float, float], int] = {}
        for i, visit in enumerate(recorder.visits):
            wp = visit.waypoint
            colour = "tab:red" if visit.reached else "black"
            ax.add_patch(Circle((wp.x_m, wp.y_m), distance_tolerance_m, fill=False, color=colour, lw=0.8))
            ax.plot(wp.x_m, wp.y_m, "x", color=colour, ms=8, zorder=4,
                    label=None if visit.reached in labelled else labels[visit.reached])
            labelled.add(visit.reached)
            # the visit index of report.json; a waypoint visited again gets its numbers stacked
            row = stacked.get((wp.x_m, wp.y_m), 0)
            stacked[(wp.x_m, wp.y_m)] = row + 1
            ax.annotate(str(i), (wp.x_m, wp.y_m), textcoords="offset points", xytext=(5, 5 + 9 * row),
                        fontsize=8, color=colour)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{title or 'route'}\nreached {reached}/{total}", fontsize=10)
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)  # outside: over no waypoint
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path


def _draw_map(ax: Any, occupancy: OccupancyMap) -> None:
    grid = occupancy.grid
    shade = np.full(grid.shape, 0.75)  # unknown: grey
    shade[grid == FREE] = 1.0
    shade[grid == OCCUPIED] = 0.2
    x0, y0, x1, y1 = occupancy.bounds()
    # rotated map origins are drawn axis-aligned over their bounds (good enough for a picture)
    ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, extent=(x0, x1, y0, y1), origin="upper",
              interpolation="nearest")
