"""The map rules for the base's rectangle (DESIGN.md §8.4), for the navigator: turns in place,
and the leading end of a straight move.

A straight step is checked by its centre's clearance (:mod:`~huskyloc.safety.corridor`), which
is exact for the sides of a body moving forward. Turning in place is not: the corners of a
rectangular base sweep a circle of its half-diagonal (0.60 m for a Husky A200, 0.99 x 0.67 m),
while a step only keeps its half-width plus a margin (``nav.step_clearance_m``, 0.37-0.40 m)
clear. So a robot that stepped past furniture, then turned towards its next vertex, swung a rear
corner into it; in the simulated cabin the paper's mode did exactly that at the living room's
plant on every seed.

:class:`TurnCheck` sweeps the rectangle, grown by the same margin a step keeps at its sides,
through the turn, and refuses the turn when any cell that is not known free (or lies outside
the map) enters it. A cell already in the margin before the turn (inside the grown rectangle,
not under the body) may stay there, but must not come under the body at any heading: counting
it against the margin would pin a robot that stopped near a wall, while ignoring it (the first
version) let a long turn swing the body's front over a cell that lay beside its flank. A cell
under the body at the start is not counted: the estimate is off by at least its depth, and no
move can be judged from it. Headings are sampled so that the corners move at most half a cell
between samples. There is no "long way round": the rectangle is symmetric about its centre, so
half a turn sweeps the whole disc of its half-diagonal, and a turn the short way (at most half a
turn) is refused only if that disc is not free.

A straight step's sides are the corridor's (:mod:`~huskyloc.safety.corridor`: the centre keeps
``nav.step_clearance_m``, more than half the width, from everything). Its leading end is not:
the step's end is checked by a disc of that radius, while the body reaches half its length
(0.495 m) ahead of its centre, so a step that ends beside a corner (an armchair's, in the cabin,
over the serial drivers) put the front corner 1 cm into it. :meth:`TurnCheck.move_free` checks
the body at the end of the move, grown by the margin at its leading end only (its sides are the
corridor's, at whatever clearance the caller gave it): together with the corridor this is the
whole region the body sweeps.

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
        self.margin_m = margin_m
        self.body_half_length_m = 0.5 * length_m
        self.body_half_width_m = 0.5 * width_m
        self.half_length_m = 0.5 * length_m + margin_m
        self.half_width_m = 0.5 * width_m + margin_m
        #: the radius the corners sweep
        self.radius_m = math.hypot(self.half_length_m, self.half_width_m)
        #: heading step: the corners move at most half a cell between samples
        self._step_rad = 0.5 * occupancy.resolution_m / self.radius_m
        self._padded: dict[int, npt.NDArray[np.bool_]] = {}

    def turn_free(self, x_m: float, y_m: float, yaw_rad: float, turn_rad: float) -> bool:
        """May the base at (x, y, yaw) turn in place by ``turn_rad`` (sign = direction)?"""
        nearby = self._nearby_blocked(x_m, y_m, self.radius_m)
        if nearby is None:
            return False
        dx, dy = nearby
        start = np.array([yaw_rad])
        under = self._inside(dx, dy, start, self.body_half_length_m, self.body_half_width_m)[0]
        grown = self._inside(dx, dy, start, self.half_length_m, self.half_width_m)[0]
        margin, new = grown & ~under, ~grown
        samples = max(1, math.ceil(abs(turn_rad) / self._step_rad))
        headings = yaw_rad + turn_rad * np.arange(1, samples + 1) / samples
        if margin.any() and self._inside(dx[margin], dy[margin], headings, self.body_half_length_m,
                                         self.body_half_width_m).any():
            return False
        return not bool(self._inside(dx[new], dy[new], headings, self.half_length_m, self.half_width_m).any())

    def move_free(self, x_m: float, y_m: float, yaw_rad: float, distance_m: float) -> bool:
        """Is the body free at the end of a straight move of ``distance_m`` (negative: back)
        from (x, y, yaw), with ``margin_m`` beyond its leading end? (module doc: the sides are
        the corridor's)"""
        reach_m = abs(distance_m) + math.hypot(self.half_length_m, self.body_half_width_m)
        nearby = self._nearby_blocked(x_m, y_m, reach_m)
        if nearby is None:
            return False
        dx, dy = nearby
        cos, sin = math.cos(yaw_rad), math.sin(yaw_rad)
        forward = dx * cos + dy * sin
        lateral = np.abs(-dx * sin + dy * cos)
        beside = lateral <= self.body_half_width_m
        under = beside & (np.abs(forward) <= self.body_half_length_m)
        if distance_m >= 0.0:
            lo_m, hi_m = distance_m - self.body_half_length_m, distance_m + self.half_length_m
        else:
            lo_m, hi_m = distance_m - self.half_length_m, distance_m + self.body_half_length_m
        return not bool((beside & ~under & (forward >= lo_m) & (forward <= hi_m)).any())

    # -- internals ------------------------------------------------------------------------------
    def _blocked_padded(self, pad_cells: int) -> npt.NDArray[np.bool_]:
        """The non-free cells, padded with ``pad_cells`` of non-free ones: a window near the edge
        needs no clipping, and the outside of the map counts as an obstacle."""
        if pad_cells not in self._padded:
            self._padded[pad_cells] = np.pad(self.occupancy.grid != FREE, pad_cells, constant_values=True)
        return self._padded[pad_cells]

    def _nearby_blocked(self, x_m: float, y_m: float,
                        radius_m: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
        """Offsets from (x, y) of the non-free cell centres within ``radius_m`` (None off the map)."""
        occ = self.occupancy
        k = math.ceil(radius_m / occ.resolution_m) + 1
        row, col = occ.world_to_cell(x_m, y_m)
        r, c = int(row) + k, int(col) + k  # in the padded grid
        if not (k <= r < occ.height_cells + k and k <= c < occ.width_cells + k):
            return None  # the centre is off the map: nothing there is known free
        window = self._blocked_padded(k)[r - k:r + k + 1, c - k:c + k + 1]
        rows, cols = np.nonzero(window)
        cx, cy = occ.cell_to_world(rows + (r - k) - k, cols + (c - k) - k)
        dx, dy = cx - x_m, cy - y_m
        near = np.hypot(dx, dy) <= radius_m
        return dx[near], dy[near]

    @staticmethod
    def _inside(dx: npt.NDArray[np.float64], dy: npt.NDArray[np.float64], headings_rad: npt.NDArray[np.float64],
                half_length_m: float, half_width_m: float) -> npt.NDArray[np.bool_]:
        """[heading, point]: the point lies in the rectangle of those half-sides at that heading."""
        cos, sin = np.cos(headings_rad)[:, None], np.sin(headings_rad)[:, None]
        forward = dx[None, :] * cos + dy[None, :] * sin
        lateral = -dx[None, :] * sin + dy[None, :] * cos
        inside: npt.NDArray[np.bool_] = (np.abs(forward) <= half_length_m) & (np.abs(lateral) <= half_width_m)
        return inside
