"""``huskyloc dataset plot``: the samples on the map with their headings (like the paper's
Figures 2 and 4) beside a polar histogram of the headings.

matplotlib (the ``[plot]`` extra) is imported only here, with the Agg backend, so it needs no
display. Without a map (none given and none in ``dataset.yaml``) the samples are drawn alone.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from huskyloc.dataset.check import check_dataset
from huskyloc.dataset.info import YAW_BINS, DatasetInfo, load_map, summarise
from huskyloc.errors import HuskylocError, InputError

if TYPE_CHECKING:
    from huskyloc.occupancy import OccupancyMap

__all__ = ["plot_dataset"]

ARROW_M = 0.25
MAX_ARROWS = 3000
PANEL_HEIGHT_IN = 6.5
HISTOGRAM_WIDTH_IN = 4.5


def _matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError as exc:
        raise HuskylocError("plotting needs matplotlib: pip install 'huskyloc[plot]'") from exc
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _draw_map(ax: Any, occupancy: OccupancyMap) -> None:
    from matplotlib.transforms import Affine2D

    from huskyloc.occupancy import FREE, OCCUPIED

    shade = np.full(occupancy.grid.shape, 0.72)  # unknown: grey
    shade[occupancy.grid == FREE] = 1.0
    shade[occupancy.grid == OCCUPIED] = 0.15
    ox, oy, yaw = occupancy.origin
    width_m = occupancy.width_cells * occupancy.resolution_m
    height_m = occupancy.height_cells * occupancy.resolution_m
    image = ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, origin="upper", interpolation="nearest",
                      extent=(ox, ox + width_m, oy, oy + height_m), zorder=0)
    if yaw:
        image.set_transform(Affine2D().rotate_around(ox, oy, yaw) + ax.transData)
    x0, y0, x1, y1 = occupancy.bounds()
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def _thin(count: int, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` evenly spread samples."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(np.int64))


def _title(info: DatasetInfo) -> str:
    text = f"{info.name}: {info.samples} samples, {len(info.sessions)} session(s)"
    if info.coverage is not None:
        text += f"\ncoverage {info.coverage.position_pct:.0f} % position ({info.coverage.basis}), " \
                f"{info.coverage.pose_pct:.0f} % pose"
    return text


def plot_dataset(root: str | Path, out: str | Path, *, map_path: str | Path | None = None,
                 max_arrows: int = MAX_ARROWS, dpi: int = 120) -> Path:
    """Write the figure to ``out`` (PNG, or any format matplotlib knows by the suffix)."""
    out_path = Path(out)
    if not out_path.parent.is_dir():
        raise InputError(f"{out_path}: folder {out_path.parent} does not exist")
    report = check_dataset(Path(root))
    info = summarise(report, map_path=map_path)
    rows = [row for _, row, _ in report.good]
    poses = np.array([[r.x_m, r.y_m, r.yaw_rad] for r in rows], dtype=np.float64).reshape(-1, 3)
    sessions = np.array([r.session for r in rows], dtype=np.int64)
    occupancy = load_map(Path(info.map_path)) if info.map_path is not None else None
    if occupancy is not None:
        x0, y0, x1, y1 = occupancy.bounds()
    elif len(poses):
        x0, y0, x1, y1 = poses[:, 0].min(), poses[:, 1].min(), poses[:, 0].max(), poses[:, 1].max()
    else:
        x0 = y0 = 0.0
        x1 = y1 = 1.0
    # size the map panel to the map's shape, so a 7 x 15 m cabin is not a sliver
    map_width_in = float(np.clip(PANEL_HEIGHT_IN * (x1 - x0 + 1.0) / (y1 - y0 + 1.0), 3.5, 12.0))
    plt = _matplotlib()
    fig = plt.figure(figsize=(map_width_in + HISTOGRAM_WIDTH_IN, PANEL_HEIGHT_IN + 0.8))
    try:
        grid = fig.add_gridspec(1, 2, width_ratios=(map_width_in, HISTOGRAM_WIDTH_IN))
        ax = fig.add_subplot(grid[0, 0])
        if occupancy is not None:
            _draw_map(ax, occupancy)
        if len(poses):
            pick = _thin(len(poses), max_arrows)
            colours = plt.get_cmap("tab10")(np.mod(sessions[pick], 10))
            ax.quiver(poses[pick, 0], poses[pick, 1], np.cos(poses[pick, 2]), np.sin(poses[pick, 2]),
                      color=colours, angles="xy", scale_units="xy", scale=1.0 / ARROW_M,
                      width=0.0025, zorder=2)
            ax.scatter(poses[pick, 0], poses[pick, 1], s=3, c=colours, zorder=3)
            if occupancy is None:
                pad = 0.5
                ax.set_xlim(poses[:, 0].min() - pad, poses[:, 0].max() + pad)
                ax.set_ylim(poses[:, 1].min() - pad, poses[:, 1].max() + pad)
            if len(pick) < len(poses):
                ax.text(0.01, 0.01, f"{len(pick)} of {len(poses)} samples shown", transform=ax.transAxes,
                        fontsize=8, zorder=4)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(_title(info), fontsize=10)
        polar = fig.add_subplot(grid[0, 1], projection="polar")
        counts, edges = np.histogram(poses[:, 2], bins=YAW_BINS, range=(-math.pi, math.pi))
        polar.bar(edges[:-1], counts, width=2 * math.pi / YAW_BINS, align="edge", color="tab:blue",
                  edgecolor="white", linewidth=0.5)
        polar.set_title(f"yaw histogram ({360 // YAW_BINS}° bins)", fontsize=10)
        fig.tight_layout()
        fig.savefig(out_path, dpi=dpi)
    finally:
        plt.close(fig)
    return out_path
