"""The map rule for rotation in place (DESIGN.md §8.4), for the navigator.

A straight step is checked by its centre's clearance (:mod:`~huskyloc.safety.corridor`), which
is exact for the sides of a body moving forward. Turning in place is not: the corners of a
rectangular base sweep a circle of its half-diagonal (0.60 m for a Husky A200, 0.99 x 0.67 m),
while a step only keeps its half-width plus a margin (``nav.step_clearance_m``, 0.37-0.40 m)
clear. So a robot that stepped past furniture, then turned towards its next vertex, swung a rear
corner into it; in the simulated cabin the paper's mode did exactly that at the living room's
plant on every seed.

:class:`TurnCheck` sweeps the rectangle, grown by the same margin a step keeps at its sides,
through the turn, and refuses the turn when any cell that is not known free (or lies outside
the map) enters it. Cells already inside the grown rectangle before the turn are not counted:
they are within the margin, not under the body, and counting them would pin a robot that
stopped near a wall, unable to turn away from it. Headings are sampled so that the corners move
at most half a cell between samples. There is no "long way round": the rectangle is symmetric
about its centre, so half a turn sweeps the whole disc of its half-diagonal, and a turn the short
way (at most half a turn) is refused only if that disc is not free.

``TurnCheck(occupancy, length_m=0.99, width_m=0.67, margin_m=0.03).turn_free(x, y, yaw, turn)``
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from huskyloc.occupancy import FREE, OccupancyMap

__all__ = ["TurnCheck"]


class TurnCheck:
    """Checks rotations in place of a ``length_m`` x ``width_m`` base (centred on its rotation
    axis) grown by ``margin_m`` on every side, against ``occupancy``."""

    def __init__(self, occupancy: OccupancyMap, *, length_m: float, width_m: float, margin_m: float):
        if not (length_m > 0.0 and width_m > 0.0 and margin_m >= 0.0):
            raise ValueError(f"need length_m > 0, width_m > 0, margin_m >= 0; got {length_m}, {width_m}, {margin_m}")
        self.occupancy = occupancy
        self.half_length_m = 0.5 * length_m + margin_m
        self.half_width_m = 0.5 * width_m + margin_m
        #: the radius the corners sweep
        self.radius_m = math.hypot(self.half_length_m, self.half_width_m)
        res_m = occupancy.resolution_m
        self._reach_cells = math.ceil(self.radius_m / res_m) + 1
        # padded with non-free cells, so that a window near the edge needs no clipping and the
        # outside of the map counts as an obstacle
        self._blocked: npt.NDArray[np.bool_] = np.pad(occupancy.grid != FREE, self._reach_cells,
                                                      constant_values=True)
        #: heading step: the corners move at most half a cell between samples
        self._step_rad = 0.5 * res_m / self.radius_m

    def turn_free(self, x_m: float, y_m: float, yaw_rad: float, turn_rad: float) -> bool:
        """May the base at (x, y, yaw) turn in place by ``turn_rad`` (sign = direction)?"""
        nearby = self._nearby_blocked(x_m, y_m)
        if nearby is None:
            return False
        dx, dy = nearby
        if dx.size == 0:
            return True
        already = self._inside(dx, dy, np.array([yaw_rad]))[0]
        dx, dy = dx[~already], dy[~already]
        if dx.size == 0:
            return True
        samples = max(1, math.ceil(abs(turn_rad) / self._step_rad))
        headings = yaw_rad + turn_rad * np.arange(1, samples + 1) / samples
        return not bool(self._inside(dx, dy, headings).any())

    # -- internals ------------------------------------------------------------------------------
    def _nearby_blocked(self, x_m: float, y_m: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
        """Offsets from (x, y) of the non-free cell centres within the swept radius (None off
        the map)."""
        occ, k = self.occupancy, self._reach_cells
        row, col = occ.world_to_cell(x_m, y_m)
        r, c = int(row) + k, int(col) + k  # in the padded grid
        if not (k <= r < occ.height_cells + k and k <= c < occ.width_cells + k):
            return None  # the centre is off the map: nothing there is known free
        window = self._blocked[r - k:r + k + 1, c - k:c + k + 1]
        rows, cols = np.nonzero(window)
        cx, cy = occ.cell_to_world(rows + (r - k) - k, cols + (c - k) - k)
        dx, dy = cx - x_m, cy - y_m
        near = np.hypot(dx, dy) <= self.radius_m
        return dx[near], dy[near]

    def _inside(self, dx: npt.NDArray[np.float64], dy: npt.NDArray[np.float64],
                headings_rad: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """[heading, point]: the point lies in the grown rectangle at that heading."""
        cos, sin = np.cos(headings_rad)[:, None], np.sin(headings_rad)[:, None]
        forward = dx[None, :] * cos + dy[None, :] * sin
        lateral = -dx[None, :] * sin + dy[None, :] * cos
        inside: npt.NDArray[np.bool_] = (np.abs(forward) <= self.half_length_m) & (np.abs(lateral) <= self.half_width_m)
        return inside
