"""The route over the map (the paper's Figure 8): occupancy grid, waypoints with their T_d
circles, the ground-truth track, the navigator's belief and the pose-source estimates.
matplotlib (the ``[plot]`` extra) is imported here only, with the Agg backend."""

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

    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    try:
        if occupancy is not None:
            _draw_map(ax, occupancy)
        tracks = recorder.tracks
        if tracks.true:
            ax.plot([p.x_m for p in tracks.true], [p.y_m for p in tracks.true], "-", color="tab:green",
                    lw=1.5, label="true (beacon)")
        if tracks.belief:
            ax.plot([p.x_m for p in tracks.belief], [p.y_m for p in tracks.belief], "--", color="tab:blue",
                    lw=1.0, label="estimated (belief)")
        if tracks.estimates:
            ax.plot([e.x_m for e in tracks.estimates], [e.y_m for e in tracks.estimates], ".", color="tab:blue",
                    ms=4, label="estimates")
        for i, visit in enumerate(recorder.visits):
            wp = visit.waypoint
            colour = "tab:red" if visit.reached else "black"
            ax.add_patch(Circle((wp.x_m, wp.y_m), distance_tolerance_m, fill=False, color=colour, lw=0.8))
            ax.plot(wp.x_m, wp.y_m, "x", color=colour, ms=8)
            ax.annotate(str(i + 1), (wp.x_m, wp.y_m), textcoords="offset points", xytext=(5, 5), fontsize=8)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(title or "route")
        ax.legend(loc="upper right", fontsize=8)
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
