"""Recovery when lost (issue 14 §3): where a turn's views agree.

When the fused filter reports itself lost (its measurements keep disagreeing with odometry and
with each other, or its estimate stands where the robot cannot be), the navigator stops, turns
in place in ``views`` stops and takes one raw localiser measurement at each. Every measurement
is moved on by the odometry since its frame, so that all of them estimate the same pose: the
robot's now. :func:`consensus` then looks for the largest group that agrees (within
``radius_m`` and ``radius_rad`` of one of its members, in free space) and, when at least
``min_votes`` views are in it, returns their mean: a small RANSAC over the turn. A network
fooled by one view is outvoted by the others; a robot in a place the network does not know
gets no consensus, and after ``max_attempts`` turns the navigator gives up (a safety stop).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from drivers.geometry import Pose2D, angle_diff, wrap_angle

__all__ = ["Consensus", "RecoveryParams", "consensus"]


@dataclass(frozen=True)
class RecoveryParams:
    """``views`` per turn, ``min_votes`` that must agree, ``radius_m``/``radius_deg`` of
    agreement, ``max_attempts`` turns before giving up."""

    views: int = 8
    min_votes: int = 4
    radius_m: float = 0.5
    radius_deg: float = 20.0
    max_attempts: int = 2

    def __post_init__(self) -> None:
        if self.views < 2 or not 1 <= self.min_votes <= self.views:
            raise ValueError(f"need views >= 2 and 1 <= min_votes <= views, got {self.views}, {self.min_votes}")
        if self.radius_m <= 0.0 or self.radius_deg <= 0.0 or self.max_attempts < 1:
            raise ValueError("radius_m, radius_deg and max_attempts must be > 0")


@dataclass(frozen=True)
class Consensus:
    """The agreed pose (``None``: no group large enough), with the votes behind it."""

    pose: Pose2D | None
    votes: int
    views: int
    #: largest distance of a member of the group from the agreed position (m)
    spread_m: float


def consensus(poses: Sequence[Pose2D], params: RecoveryParams,
              is_free: Callable[[float, float], bool] | None = None) -> Consensus:
    """The mean of the largest group of ``poses`` (all of the same instant) that agree; see the
    module doc. Poses where ``is_free`` is False take no part (the robot cannot be there)."""
    candidates = [p for p in poses if is_free is None or is_free(p.x_m, p.y_m)]
    if not candidates:
        return Consensus(None, 0, len(poses), math.inf)
    xy = np.array([(p.x_m, p.y_m) for p in candidates], dtype=np.float64)
    yaw = np.array([p.yaw_rad for p in candidates], dtype=np.float64)
    radius_rad = math.radians(params.radius_deg)
    distance = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    turn = np.abs(np.angle(np.exp(1j * (yaw[:, None] - yaw[None, :]))))
    agree = (distance <= params.radius_m) & (turn <= radius_rad)
    votes = agree.sum(axis=1)
    # the most votes; among equals, the tightest group (sum of distances to its members)
    tightness = np.where(agree, distance, 0.0).sum(axis=1)
    best = int(np.lexsort((tightness, -votes))[0])
    members = np.flatnonzero(agree[best])
    x_m, y_m = (float(v) for v in xy[members].mean(axis=0))
    ref = float(yaw[best])
    yaw_rad = wrap_angle(ref + float(np.mean([angle_diff(float(v), ref) for v in yaw[members]])))
    spread_m = float(np.hypot(xy[members, 0] - x_m, xy[members, 1] - y_m).max())
    if len(members) < params.min_votes or (is_free is not None and not is_free(x_m, y_m)):
        return Consensus(None, len(members), len(poses), spread_m)
    t_mono_s = max(p.t_mono_s for p in candidates)
    return Consensus(Pose2D(x_m, y_m, yaw_rad, t_mono_s), len(members), len(poses), spread_m)
