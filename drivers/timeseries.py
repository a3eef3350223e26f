"""One bounded buffer of time-stamped readings, asked for the value *at* a time (DESIGN.md §4).

A :class:`TimeSeries` keeps readings sorted by ``t_mono_s`` and answers :meth:`TimeSeries.at`
by interpolating between the two readings that bracket the time. The rules, in one place:

- **gap**: two readings further apart than ``max_gap_s`` bracket nothing (``None``): a value
  between them would be a guess;
- **holes**: a ``None`` reading (an invalid fix) is kept in time order and nothing is
  interpolated across it;
- **hold**: just outside the span, the nearest reading is returned while it is at most
  ``hold_s`` away (a sensor stream read slightly ahead of its newest sample); ``hold_s=0``
  answers only inside the span;
- **order**: ``ordered=True`` drops a reading not newer than the newest (one sensor's own
  stream: a late or repeated sample is noise); ``ordered=False`` inserts it in time order and
  a reading at an existing time replaces the old one (a re-delivered fix);
- **bounds**: readings older than the newest minus ``history_s``, and beyond ``max_len``, are
  dropped, so the buffer never grows.

Not thread-safe: the owner serialises (huskyloc's beacon pose source under its lock,
:class:`drivers.sim.pose_link.PoseFollower` under its condition).

It lives in ``drivers/`` (pure, no I/O) so that the simulator's pose histories
(:meth:`drivers.sim.world.SimWorld.pose_at`, :class:`drivers.sim.pose_link.PoseFollower`) and
huskyloc's pose sources share one set of rules; ``drivers/`` never imports ``huskyloc``.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from typing import Generic, NamedTuple, TypeVar

__all__ = ["DEFAULT_HISTORY_S", "Reading", "TimeSeries"]

#: how much history a buffer keeps by default; a consumer asking further back gets None
DEFAULT_HISTORY_S = 10.0

T = TypeVar("T")


class Reading(NamedTuple, Generic[T]):
    """One stored reading; ``value`` is ``None`` for a hole."""

    t_mono_s: float
    value: T | None


class TimeSeries(Generic[T]):
    """Time-indexed readings with interpolation, a gap rule, holes and bounds (module doc)."""

    def __init__(self, interpolate: Callable[[T, T, float], T], *, max_gap_s: float,
                 hold_s: float = 0.0, history_s: float | None = DEFAULT_HISTORY_S,
                 max_len: int | None = None, ordered: bool = False):
        if max_gap_s <= 0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        if hold_s < 0:
            raise ValueError(f"hold_s must be >= 0, got {hold_s}")
        if max_len is not None and max_len < 2:
            raise ValueError(f"max_len must be >= 2 (two readings bracket a time), got {max_len}")
        self._interpolate = interpolate
        self.max_gap_s = max_gap_s
        self.hold_s = hold_s
        self.history_s = history_s
        self.max_len = max_len
        self.ordered = ordered
        self._times: list[float] = []
        self._values: list[T | None] = []

    def __len__(self) -> int:
        return len(self._times)

    def add(self, t_mono_s: float, value: T | None) -> bool:
        """Store a reading (``None``: a hole); returns False when ``ordered`` dropped it."""
        times = self._times
        if self.ordered and times and t_mono_s <= times[-1]:
            return False
        index = bisect.bisect_right(times, t_mono_s)
        if index > 0 and times[index - 1] == t_mono_s:
            self._values[index - 1] = value  # a re-delivered reading replaces
            return True
        times.insert(index, t_mono_s)
        self._values.insert(index, value)
        drop = 0
        if self.history_s is not None:
            drop = bisect.bisect_left(times, times[-1] - self.history_s)
        if self.max_len is not None:
            drop = max(drop, len(times) - self.max_len)
        if drop:
            del times[:drop]
            del self._values[:drop]
        return True

    def clear(self) -> None:
        """Forget every reading (a teleported robot: its past is no longer between two poses)."""
        self._times.clear()
        self._values.clear()

    def newest(self) -> Reading[T] | None:
        """The newest reading, hole or not."""
        return Reading(self._times[-1], self._values[-1]) if self._times else None

    def latest_valid(self) -> Reading[T] | None:
        """The newest reading that is not a hole."""
        for index in range(len(self._times) - 1, -1, -1):
            if self._values[index] is not None:
                return Reading(self._times[index], self._values[index])
        return None

    def at(self, t_mono_s: float) -> tuple[T, float] | None:
        """The value at ``t_mono_s`` and the spacing of the readings it came from (``gap_s``:
        0 for an exact hit, the distance to the held reading outside the span), or ``None``
        (empty, a hole, a gap over ``max_gap_s``, or outside the span by more than ``hold_s``)."""
        times, values = self._times, self._values
        index = bisect.bisect_left(times, t_mono_s)
        if index < len(times) and times[index] == t_mono_s:
            exact = values[index]
            return None if exact is None else (exact, 0.0)
        if index == 0 or index == len(times):
            if not times:
                return None
            nearest = 0 if index == 0 else len(times) - 1
            held, away_s = values[nearest], abs(times[nearest] - t_mono_s)
            return None if held is None or away_s > self.hold_s else (held, away_s)
        before, after = values[index - 1], values[index]
        if before is None or after is None:
            return None
        t0, t1 = times[index - 1], times[index]
        gap_s = t1 - t0
        if gap_s > self.max_gap_s:
            return None
        return self._interpolate(before, after, (t_mono_s - t0) / gap_s), gap_s
