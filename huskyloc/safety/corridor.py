"""The map rule for translation (DESIGN.md §8.4), once for every mover: capture's
:class:`MapGuard` (every command of every mode), nav's step check (every step of Algorithm 1)
and, later, a grid planner's edges all ask :meth:`StepCorridor.segment_free`.

A robot of footprint radius ``r`` (plus margin: ``clearance_m``) stays clear of every
occupied and unknown cell when its *centre* stays at least ``clearance_m`` from them. A
straight step from A to B is sampled every half cell and allowed when:

1. every sample lies in a known-free cell inside the map, and
2. the step starts with its full clearance (A at least ``clearance_m`` from anything not
   free): every sample keeps ``clearance_m``, i.e. the step stays in the inflated map; or
3. the step starts inside the inflated band (teleop, pose noise, a robot placed there): no
   sample comes closer to a non-free cell than A is, and B is further than A. The robot may
   back away from a wall; it may neither approach it nor slide along it.

Why this rule, for both callers. Capture's old escape rule compared only the end with the
start, so a step could pass a corner closer than it began; nav's old rule allowed every
sample one cell closer than the start ("quantisation slack"), so a robot re-checking from
where it stopped could creep one cell nearer per step until it touched the wall (per frame in
capture, that is a creep at walking speed). The shared rule keeps the stricter half of each:
inside the band the clearance of the cell under the robot never decreases, whatever the
number of steps, so nothing but backing out is possible; outside it, the footprint never
enters the band. This rule does not judge rotation in place: capture's random walk keeps its
centre a whole footprint radius from everything, where any turn is free; the navigator, whose
steps may pass closer, checks each turn with :mod:`huskyloc.safety.turning`.

``StepCorridor(occupancy, clearance_m).segment_free(x0_m, y0_m, x1_m, y1_m)``
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from drivers.geometry import Pose2D, wrap_angle
from drivers.types import VelocityCommand
from huskyloc.occupancy import FREE, OccupancyMap

__all__ = ["MapGuard", "StepCorridor"]

#: clearances are read from one float grid; this only absorbs float noise in the comparisons
_EPS_M = 1e-6


class StepCorridor:
    """Checks straight steps against ``occupancy`` for a robot needing ``clearance_m`` round
    its centre (nav: ``nav.step_clearance_m``; capture: footprint + ``map.inflation_margin_m``).
    Satisfies :class:`huskyloc.nav.types.StepChecker`."""

    def __init__(self, occupancy: OccupancyMap, clearance_m: float):
        if not clearance_m >= 0.0:
            raise ValueError(f"clearance_m must be >= 0, got {clearance_m}")
        self.occupancy = occupancy
        self.clearance_m = clearance_m
        #: the map with every cell closer than ``clearance_m`` to a non-free one marked occupied:
        #: where the robot's centre may be (a planner's grid)
        self.free_map = occupancy.inflate(clearance_m)
        #: the sampling step along a segment (half a cell: no cell is jumped over)
        self.step_m = occupancy.resolution_m / 2.0

    def is_free(self, x_m: float, y_m: float) -> bool:
        """The robot fits at (x, y) with its full clearance (outside the inflated band)."""
        return self.free_map.is_free(x_m, y_m)

    def clearance_at(self, x_m: float, y_m: float) -> float:
        """Metres from (x, y) to the nearest non-free cell (0 in or off a non-free cell)."""
        return self.occupancy.clearance_m(x_m, y_m)

    def segment_free(self, x0_m: float, y0_m: float, x1_m: float, y1_m: float) -> bool:
        """May the robot go straight from (x0, y0) to (x1, y1)? (the rule in the module docstring)"""
        grid = self.occupancy
        length_m = math.hypot(x1_m - x0_m, y1_m - y0_m)
        samples = max(2, math.ceil(length_m / self.step_m) + 1)
        t = np.linspace(0.0, 1.0, samples)
        xs, ys = x0_m + t * (x1_m - x0_m), y0_m + t * (y1_m - y0_m)
        if not bool(np.all(grid.value_at(xs, ys) == FREE)):
            return False
        rows, cols = grid.world_to_cell(xs, ys)
        clearance: npt.NDArray[np.float64] = grid.clearance_grid()[rows, cols]
        start_m = float(clearance[0])
        if start_m >= self.clearance_m:
            return bool(np.all(clearance >= self.clearance_m))
        # inside the band: back away only (never closer anywhere, further at the end)
        return bool(np.all(clearance >= start_m - _EPS_M)) and float(clearance[-1]) > start_m + _EPS_M

    def free_run_m(self, pose: Pose2D, heading_rad: float, max_m: float) -> float:
        """How far the robot can go from ``pose`` along ``heading_rad`` (up to ``max_m``) with
        its full clearance: the first sample outside the inflated map ends the run."""
        steps = np.arange(0.0, max_m + self.step_m, self.step_m)
        xs = pose.x_m + steps * math.cos(heading_rad)
        ys = pose.y_m + steps * math.sin(heading_rad)
        blocked = np.nonzero(self.free_map.value_at(xs, ys) != FREE)[0]
        if blocked.size == 0:
            return max_m
        return max(0.0, float(steps[blocked[0]]) - self.step_m)


class MapGuard:
    """Cuts the translation of any command whose stopping segment :class:`StepCorridor` refuses.

    The segment is what the robot covers before it stands still if this were the last command:
    one missed command period (``reaction_s``, the base's command timeout) plus braking at
    ``accel_mps2`` plus ``margin_m``, along the heading (behind it when reversing)."""

    def __init__(self, occupancy: OccupancyMap, inflation_m: float, *, accel_mps2: float,
                 reaction_s: float, margin_m: float = 0.05):
        self.corridor = StepCorridor(occupancy, inflation_m)
        self.occupancy = occupancy
        self.inflation_m = inflation_m
        self.free_map = self.corridor.free_map
        self.step_m = self.corridor.step_m
        self.accel_mps2 = accel_mps2
        self.reaction_s = reaction_s
        self.margin_m = margin_m

    def stopping_m(self, linear_mps: float) -> float:
        """Distance covered before standing still: a missed command period, then braking."""
        speed = abs(linear_mps)
        return speed * self.reaction_s + speed * speed / (2.0 * self.accel_mps2) + self.margin_m

    def is_free(self, x_m: float, y_m: float) -> bool:
        return self.corridor.is_free(x_m, y_m)

    def free_run_m(self, pose: Pose2D, heading_rad: float, max_m: float) -> float:
        return self.corridor.free_run_m(pose, heading_rad, max_m)

    def allows(self, pose: Pose2D, linear_mps: float) -> bool:
        if linear_mps == 0.0:
            return True
        heading = pose.yaw_rad if linear_mps > 0 else wrap_angle(pose.yaw_rad + math.pi)
        distance = self.stopping_m(linear_mps)
        return self.corridor.segment_free(pose.x_m, pose.y_m, pose.x_m + distance * math.cos(heading),
                                          pose.y_m + distance * math.sin(heading))

    def limit(self, pose: Pose2D, command: VelocityCommand) -> VelocityCommand:
        if self.allows(pose, command.linear_mps):
            return command
        return VelocityCommand(0.0, command.angular_radps)
